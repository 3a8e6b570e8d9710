"""Options shared by several commands, the choices click lists and checks, and the profile resolution they all use.

Every option names its value (an explicit metavar: ``FILE``, ``SECONDS``, ``raw|rvl``…; flags none), so the help
never shows typer's type names; a closed set of values is an Enum, so click lists it in the help and refuses
anything else as a usage error (exit 2) naming the choices.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup

from follow.profile import Profile, load_profile

FLAG = ""  # the metavar of a flag: it takes no value


def _plain_help_option(option: Any) -> Any:
    if option is not None:
        option.metavar = FLAG  # typer would show its type, <bool>
    return option


class NamedArgument(TyperArgument):
    """An argument shown by its metavar alone (typer would add its type, e.g. ``<path>``)."""

    def display_type_rich(self, ctx: Any) -> str | None:
        """No type column: the metavar says it."""
        return None


class Command(TyperCommand):
    """A command whose ``--help`` shows the metavars only: no value type for ``--help`` (typer's own option) nor for
    arguments that have a metavar."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for param in self.params:
            if type(param) is TyperArgument and param.metavar is not None:
                param.__class__ = NamedArgument

    def get_help_option(self, ctx: Any) -> Any:
        """The help option, as a flag."""
        return _plain_help_option(super().get_help_option(ctx))


class Group(TyperGroup):
    """A group whose ``--help`` shows no value type."""

    def get_help_option(self, ctx: Any) -> Any:
        """The help option, as a flag."""
        return _plain_help_option(super().get_help_option(ctx))


def choices(enum: type[StrEnum]) -> str:
    """``a|b|c``: the metavar of an Enum option."""
    return "|".join(e.value for e in enum)


# ---------------------------------------------------------------- closed sets of values (checked by tests against the
# library's own lists, so that they cannot drift apart)
class Association(StrEnum):
    """`follow evaluate --associate` (:data:`follow.evaluate.ASSOCIATIONS`)."""

    interpolate = "interpolate"
    nearest = "nearest"


class Backend(StrEnum):
    """``perception.backend``."""

    exact = "exact"
    fast = "fast"


class NearestMethod(StrEnum):
    """``perception.nearest.method``."""

    raw = "raw"
    robust = "robust"


class DepthFormat(StrEnum):
    """How a recording stores depth (:data:`follow.formats.topics.DEPTH_FORMATS`)."""

    raw = "raw"
    rvl = "rvl"


class ColorFormat(StrEnum):
    """How a recording stores the registered colour (:data:`follow.formats.color_images.COLOR_FORMATS`)."""

    raw = "raw"
    jpeg = "jpeg"


class DepthEncoding(StrEnum):
    """How image files store depth (:data:`follow.importers.images.IMAGE_DEPTH_ENCODINGS`)."""

    plain = "plain"
    sun = "sun"


class PcdFormat(StrEnum):
    """PCD data formats (:data:`follow.sessions.inspect.PCD_FORMATS`)."""

    binary = "binary"
    ascii = "ascii"
    binary_compressed = "binary_compressed"


class Scenario(StrEnum):
    """Synthetic scenarios (``camera.scenario``)."""

    thesis_xyz = "thesis-xyz"
    lissajous = "lissajous"
    steps = "steps"
    still = "still"
    teleport = "teleport"
    open_hand_wave = "open-hand-wave"
    point_rotate = "point-rotate"
    enter_leave = "enter-leave"
    furniture = "furniture"
    point_still = "point-still"


class Objective(StrEnum):
    """Sweep / tune ranking columns (:data:`follow.sweep.spec.OBJECTIVES`)."""

    worst_accuracy_pct = "worst_accuracy_pct"
    accuracy_x_pct = "accuracy_x_pct"
    accuracy_y_pct = "accuracy_y_pct"
    accuracy_z_pct = "accuracy_z_pct"
    rmse_mm = "rmse_mm"
    lag_ms = "lag_ms"
    peak_tcp_speed_m_s = "peak_tcp_speed_m_s"
    still_path_mm_s = "still_path_mm_s"
    still_p2p_mm = "still_p2p_mm"
    target_jump_fraction = "target_jump_fraction"
    target_frames_without_hand = "target_frames_without_hand"
    target_coverage = "target_coverage"
    rmse_still_mm = "rmse_still_mm"
    accuracy_still_pct = "accuracy_still_pct"


# ---------------------------------------------------------------- options of several commands
ProfileOpt = Annotated[str, typer.Option("--profile", "-p", metavar="NAME|FILE",
                                         help="Profile name (see `follow profiles list`) or YAML path.")]
SetOpt = Annotated[list[str] | None,
                   typer.Option("--set", metavar="KEY=VALUE",
                                help="Override a profile key: --set perception.sor.k=30 (repeatable).")]
JsonOpt = Annotated[bool, typer.Option("--json", metavar=FLAG, help="Print a JSON summary on stdout instead of tables.")]
ForceOpt = Annotated[bool, typer.Option("--force", metavar=FLAG, help="Overwrite the output file if it exists.")]
DepthTopicOpt = Annotated[str | None, typer.Option("--depth-topic", metavar="TOPIC",
                                                   help="Depth Image, CompressedImage or PointCloud2 topic (when "
                                                        "several).")]
ScenarioOpt = Annotated[Scenario | None, typer.Option("--scenario", metavar=choices(Scenario),
                                                      help="Synthetic scenario (default: the profile's).")]


def enum_value(choice: StrEnum | None) -> str | None:
    """The plain value of an Enum option (None stays None)."""
    return None if choice is None else choice.value


def resolve_profile(name: str, overrides: list[str] | None, extra: list[str] | None = None) -> Profile:
    """Load ``name`` with the command's own settings first, then the user's ``--set`` overrides."""
    return load_profile(name, [*(extra or []), *(overrides or [])])
