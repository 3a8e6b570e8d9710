"""The profile reference (docs/profiles.md), generated from :mod:`follow.profile`'s dataclasses.

Every leaf key of :class:`follow.profile.Profile` becomes one table row: its dotted name, type, unit, range (the
field metadata's ``lo`` / ``hi`` / ``gt``, or the choices of a ``Literal``), default and meaning (the metadata's
``doc``); each section starts with its class docstring. ``make docs`` writes the file
(``python -m follow.profile_docs > docs/profiles.md``) and ``tests/unit/test_profile_docs.py`` asserts it is current.
Pure: it reads the classes, nothing else.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import types
import typing
from typing import Any, Literal, Union

from follow.profile import Profile

HEADER = "| key | type | unit | range | default | meaning |\n|---|---|---|---|---|---|"

INTRO = """\
# Profile reference

<!-- Generated from follow/profile.py by `make docs` (follow/profile_docs.py): edit the fields' metadata there,
then run `make docs`; tests/unit/test_profile_docs.py fails while this file is stale. -->

A profile is a YAML file that selects and parameterises every stage of the engine. It has the sections `camera`,
`perception`, `mapping`, `planner`, `robot`, `safety` and `run`, plus `name`, `description` and `extends`.
The shipped profiles are in `profiles/` (`follow profiles list` lists those found: `$FOLLOW_PROFILE_PATH`, then
`./profiles`, then the shipped ones; `follow profiles show NAME` prints one fully resolved).

- `extends: NAME` starts from another profile (a file of that name beside this one first, else by name) and merges
  this file's keys over it (nested sections key by key); `description` is not inherited.
- `--set a.b.c=VALUE` on every command that takes `--profile` overrides one key after loading (VALUE is parsed
  as YAML, e.g. `--set perception.sor.k=30`, `--set robot.q_start_deg=[0,-90,90,-90,-90,0]`).
- Loading is strict and happens before any device opens: an unknown key is an error that names its dotted path
  and the nearest valid key; a wrong type or a value out of range names the key and what is allowed
  (`follow profiles check FILE`).
- Constraints between keys: `perception.crop.min_depth_m` < `perception.crop.max_depth_m`;
  `safety.singularity_slow_from` < `safety.singularity_halt_at`; `safety.workspace_min_m` < `safety.workspace_max_m`
  on every axis; with `robot.sim_plant: servoj`, `robot.sim_latency_s` ≥ `robot.servoj_lookahead_s`; with
  `perception.tracking.enabled`, `perception.tracking.window_m` > `perception.tracking.switch_margin_m`,
  `perception.tracking.gate_radius_m` ≥ `perception.tracking.separation_m`, and `perception.tracking.acquire_s`
  and `lost_s` either 0 or at least one frame (1 / `camera.fps_hz`);
  `mapping.smoothing.predict_full_speed_m_s` ≥ `mapping.smoothing.predict_min_speed_m_s`.

How to read the tables: *range* `[a, b]` includes both ends, `(a, b]` excludes `a`, `∞` means no bound; a list
of choices is the complete set of allowed values; `—` means no unit (a ratio or a multiplier, a choice, text) or
no range. A list type `[float × 3]` is written in YAML as `[x, y, z]`; `null` is YAML's null (written `null` or
`~`); `°` is degrees. The camera frame is the depth camera's optical frame (x right, y down, z forward; see
`follow/cameras/scene.py`); the robot base frame is the controller's `base` frame.
"""


def number_text(value: float) -> str:
    """A number as written in the tables: whole floats without ``.0``, others in Python's shortest exact form."""
    if isinstance(value, bool):
        raise TypeError(f"{value!r} is not a number")
    if isinstance(value, int):
        return str(value)
    if math.isfinite(value) and value.is_integer() and abs(value) < 1e16:
        return str(int(value))
    return repr(float(value))


def value_text(value: Any) -> str:
    """A default value in YAML flow syntax: ``null``, ``true``, ``"text"``, ``0.5``, ``[1, 0, 0]``."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return number_text(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    raise TypeError(f"no text for a default of type {type(value).__name__}")


def _optional(tp: Any) -> tuple[Any, bool]:
    """(the type inside ``X | None``, whether None is allowed)."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = typing.get_args(tp)
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported union {tp}")
        return inner[0], type(None) in args
    return tp, False


def type_text(tp: Any) -> str:
    """``float``, ``int``, ``bool``, ``string``, ``[float × 3]`` …, with `` or null`` when None is allowed."""
    inner, nullable = _optional(tp)
    origin = typing.get_origin(inner)
    if origin is Literal:
        kinds = {type(a) for a in typing.get_args(inner)}
        text = "string" if kinds == {str} else " or ".join(sorted(k.__name__ for k in kinds))
    elif origin is tuple:
        items = typing.get_args(inner)
        text = f"[{type_text(items[0])} × {len(items)}]"
    else:
        names = {float: "float", int: "int", bool: "bool", str: "string"}
        if inner not in names:
            raise TypeError(f"no text for the type {inner}")
        text = names[inner]
    return text + (" or null" if nullable else "")


def range_text(tp: Any, meta: dict[str, Any]) -> str:
    """The allowed values: the choices of a ``Literal``, or the interval of ``lo`` / ``hi`` / ``gt``; ``—`` for none."""
    inner, _ = _optional(tp)
    if typing.get_origin(inner) is Literal:
        return ", ".join(f"`{a}`" for a in typing.get_args(inner))
    lo, hi, gt = meta.get("lo"), meta.get("hi"), meta.get("gt")
    if lo is None and hi is None and gt is None:
        return "—"
    if gt is not None and (lo is None or gt >= lo):
        lower = f"({number_text(gt)}"
    elif lo is not None:
        lower = f"[{number_text(lo)}"
    else:
        lower = "(−∞"
    upper = f"{number_text(hi)}]" if hi is not None else "∞)"
    return f"{lower}, {upper}"


def _cell(text: str) -> str:
    """Table-cell safe text: no pipes, no line breaks."""
    return " ".join(text.replace("|", "\\|").split())


def _markdown(docstring: str | None) -> str:
    """A class docstring as Markdown: reST double backticks become single ones."""
    return re.sub(r"``([^`]+)``", r"`\1`", inspect.cleandoc(docstring or ""))


@dataclasses.dataclass(frozen=True)
class KeyDoc:
    """One leaf key: its dotted name and the cells of its row."""

    key: str
    type: str
    unit: str
    range: str
    default: str
    meaning: str

    def row(self) -> str:
        """The Markdown table row."""
        cells = [f"`{self.key}`", self.type, self.unit or "—", self.range, f"`{self.default}`", self.meaning or "—"]
        return "| " + " | ".join(_cell(c) for c in cells) + " |"


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"profile field {f.name} has no default")


def sections(cls: type = Profile, prefix: str = "") -> list[tuple[str, type, list[KeyDoc]]]:
    """(dotted section name, its class, its leaf keys) for ``cls`` and every section below it, depth first; the top
    level's name is ``""``."""
    hints = typing.get_type_hints(cls)
    keys: list[KeyDoc] = []
    below: list[tuple[str, type, list[KeyDoc]]] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        dotted = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            below += sections(typing.cast(type, tp), dotted + ".")
            continue
        meta = dict(f.metadata)
        keys.append(KeyDoc(dotted, type_text(tp), str(meta.get("unit", "")), range_text(tp, meta),
                           value_text(_default(f)), str(meta.get("doc", ""))))
    return [(prefix.rstrip("."), cls, keys), *below]


def key_docs() -> list[KeyDoc]:
    """Every leaf key of a profile, in the order of the reference."""
    return [k for _, _, keys in sections() for k in keys]


def profile_reference_markdown() -> str:
    """The whole reference (docs/profiles.md) as Markdown text."""
    parts = [INTRO]
    for name, cls, keys in sections():
        title = "Top level" if not name else f"`{name}`"
        parts.append(f"## {title}\n")
        doc = _markdown(cls.__doc__) if name else "The profile's own name and description."
        parts.append(doc + "\n")
        if keys:
            parts.append(HEADER + "\n" + "\n".join(k.row() for k in keys) + "\n")
        else:
            parts.append("This section holds only the sections below it.\n")
    return "\n".join(parts)


if __name__ == "__main__":
    print(profile_reference_markdown(), end="")
