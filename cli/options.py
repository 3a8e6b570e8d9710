"""Options shared by several commands, and the profile resolution they all use."""

from __future__ import annotations

from typing import Annotated

import typer

from follow.profile import Profile, load_profile

ProfileOpt = Annotated[str, typer.Option("--profile", "-p", help="Profile name (see `follow profiles list`) or YAML path.")]
SetOpt = Annotated[list[str] | None,
                   typer.Option("--set", help="Override a profile key: --set perception.sor.k=30 (repeatable).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout instead of tables.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite the output file if it exists.")]


def resolve_profile(name: str, overrides: list[str] | None, extra: list[str] | None = None) -> Profile:
    """Load ``name`` with the command's own settings first, then the user's ``--set`` overrides."""
    return load_profile(name, [*(extra or []), *(overrides or [])])
