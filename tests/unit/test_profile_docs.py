"""docs/profiles.md: generated from follow/profile.py and current; every leaf key has a row whose default, range and
unit are the field's own (read back from the file and compared with the dataclasses, not with the generator)."""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union

import pytest
import yaml

from follow.profile import Profile
from follow.profile_docs import profile_reference_markdown

DOC = Path(__file__).resolve().parents[2] / "docs" / "profiles.md"
ROW = re.compile(r"^\| `([a-z0-9_.]+)` \| (.*) \|$")


@dataclasses.dataclass(frozen=True)
class Leaf:
    """A leaf key of the profile schema as the dataclasses define it."""

    dotted: str
    tp: Any
    default: Any
    meta: dict[str, Any]


def _leaves(cls: type = Profile, prefix: str = "") -> list[Leaf]:
    hints = typing.get_type_hints(cls)
    out: list[Leaf] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += _leaves(typing.cast(type, tp), f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        out.append(Leaf(f"{prefix}{f.name}", tp, default, dict(f.metadata)))
    return out


LEAVES = _leaves()


def _rows(text: str) -> dict[str, list[str]]:
    """Key → its cells (type, unit, range, default, meaning) for every key row of the reference's tables."""
    rows: dict[str, list[str]] = {}
    for line in text.splitlines():
        m = ROW.match(line)
        if m:
            assert m.group(1) not in rows, f"{m.group(1)} has two rows"
            rows[m.group(1)] = [c.replace("\\|", "|") for c in re.split(r"(?<!\\) \| ", m.group(2))]
    return rows


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def _literal_choices(tp: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(tp) in (Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    return typing.get_args(tp) if typing.get_origin(tp) is Literal else None


def _bounds(cell: str) -> dict[str, float | None]:
    """``(0, 3600]`` → gt 0, hi 3600; ``[1, 100]`` → lo 1, hi 100; ``—`` → no bounds."""
    if cell == "—":
        return {"lo": None, "hi": None, "gt": None}
    m = re.fullmatch(r"([\[(])([^,]+), ([^\])]+)([\])])", cell)
    assert m, f"range {cell!r} is not an interval"
    opening, low, high, closing = m.groups()
    lower = None if low == "−∞" else float(low)
    upper = None if high == "∞" else float(high)
    assert (closing == ")") == (upper is None), f"range {cell!r}: only ∞ is open at the top"
    return {"lo": lower if opening == "[" else None, "gt": lower if opening == "(" else None, "hi": upper}


def check_reference(text: str) -> None:
    """Assert that ``text`` has exactly one row per leaf key, with the field's default, range, unit and meaning."""
    rows = _rows(text)
    assert set(rows) == {leaf.dotted for leaf in LEAVES}, (
        f"missing rows: {sorted({leaf.dotted for leaf in LEAVES} - set(rows))}; "
        f"rows for no key: {sorted(set(rows) - {leaf.dotted for leaf in LEAVES})}")
    for leaf in LEAVES:
        _type, unit, rng, default, meaning = rows[leaf.dotted]
        assert default.startswith("`") and default.endswith("`"), f"{leaf.dotted}: default {default!r} not quoted"
        shown = yaml.safe_load(default[1:-1])
        assert _plain(shown) == _plain(leaf.default), f"{leaf.dotted}: the reference says {shown!r}, the default is " \
                                                       f"{leaf.default!r}"
        choices = _literal_choices(leaf.tp)
        if choices is not None:
            assert rng == ", ".join(f"`{c}`" for c in choices), f"{leaf.dotted}: choices {rng!r}, allowed {choices}"
        else:
            found = _bounds(rng)
            for bound in ("lo", "hi", "gt"):
                expected = leaf.meta.get(bound)
                got = found[bound]
                assert (got is None) == (expected is None) and (got is None or math.isclose(got, expected)), (
                    f"{leaf.dotted}: range {rng!r} but {bound} is {expected!r}")
        assert unit == (leaf.meta.get("unit") or "—"), f"{leaf.dotted}: unit {unit!r}, metadata {leaf.meta.get('unit')!r}"
        assert leaf.meta.get("doc"), f"{leaf.dotted} has no doc in its field metadata (follow/profile.py)"
        assert meaning == " ".join(str(leaf.meta["doc"]).split()), f"{leaf.dotted}: meaning {meaning!r}"


def test_the_reference_is_generated_and_current() -> None:
    assert DOC.read_text(encoding="utf-8") == profile_reference_markdown(), (
        "docs/profiles.md is stale: run `make docs` (python -m follow.profile_docs > docs/profiles.md)")


def test_every_key_appears_with_its_default_range_unit_and_meaning() -> None:
    check_reference(DOC.read_text(encoding="utf-8"))


@pytest.mark.parametrize(("old", "new"), [
    ("| (0, 1] | `0.25` | TCP speed cap", "| (0, 1] | `0.3` | TCP speed cap"),
    ("`safety.max_tcp_speed_m_s` | float | m/s | (0, 1] |", "`safety.max_tcp_speed_m_s` | float | m/s | [0, 1] |"),
    ("`camera.depth_format` | string | — | `raw`, `rvl` |", "`camera.depth_format` | string | — | `raw` |"),
    ("`robot.q_start_deg` | [float × 6] | ° |", "`robot.q_start_deg` | [float × 6] | rad |"),
])
def test_the_check_catches_a_wrong_row(old: str, new: str) -> None:
    text = profile_reference_markdown()
    assert old in text
    with pytest.raises(AssertionError):
        check_reference(text.replace(old, new))


def test_the_check_catches_a_missing_row() -> None:
    text = "\n".join(line for line in profile_reference_markdown().splitlines() if "`run.rate`" not in line)
    with pytest.raises(AssertionError, match=r"run\.rate"):
        check_reference(text)
