"""Profile fuzzing: random edits of the shipped YAML files give either a valid profile or a ConfigError that names
the edited dotted key — never an exception from deeper code.

Edits: deleted keys, keys renamed with typos, wrong types, out-of-range and boundary numbers, nested garbage, wrong
``extends``, any known key set to garbage, ``--set`` overrides, and raw damage to the file's bytes (truncation, bit
flips, other encodings). ``FOLLOW_FUZZ_EXAMPLES=N`` runs N examples per property.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Union

import pytest
import yaml
from hypothesis import example, given
from hypothesis import strategies as st

from follow.errors import ConfigError
from follow.profile import Profile, list_profiles, load_profile, profile_from_dict
from tests.conftest import REPO, run_follow
from tests.reliability.fuzz import fuzz_settings

SHIPPED = sorted((REPO / "profiles").glob("*.yaml"))
SHIPPED_DATA = {p.stem: yaml.safe_load(p.read_text(encoding="utf-8")) for p in SHIPPED}


# ---------------------------------------------------------------- the key space of a profile
@dataclasses.dataclass(frozen=True)
class Key:
    """A leaf key of the profile schema: its dotted path, type and range metadata."""

    dotted: str
    tp: Any
    meta: dict[str, Any]


def _walk(cls: type, prefix: str = "") -> list[Key]:
    keys: list[Key] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        dotted = f"{prefix}{f.name}"
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            keys += _walk(typing.cast(type, tp), dotted + ".")
        else:
            keys.append(Key(dotted, tp, dict(f.metadata)))
    return keys


KEYS = _walk(Profile)
SECTIONS = sorted({k.dotted.rsplit(".", 1)[0] for k in KEYS if "." in k.dotted})


def _base(tp: Any) -> Any:
    """``float`` for ``float | None`` and so on."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return inner[0]
    return tp


# ---------------------------------------------------------------- garbage
_text = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12)
_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(10**300, 10**400), st.integers(-10**400, -10**300),
    st.floats(allow_nan=True, allow_infinity=True), _text,
    st.sampled_from(["", "nan", ".inf", "1e400", "~", "yes", "0x10", "1_000", "\x00", "a" * 300, "../../etc/passwd"]),
)
garbage = st.recursive(_scalar, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_text, inner, max_size=3),
                       max_leaves=10)


def _boundaries(key: Key) -> list[Any]:
    """Numbers on and just beyond a numeric key's limits (and the types it must refuse)."""
    lo, hi, gt = key.meta.get("lo"), key.meta.get("hi"), key.meta.get("gt")
    out: list[Any] = [0, -1, 1.5, 10**9, -(10**9), math.nan, math.inf, -math.inf, "1.0", True]
    for b in (lo, hi, gt):
        if b is not None:
            out += [b, b - 1e-9 * max(1.0, abs(b)), b + 1e-9 * max(1.0, abs(b)), math.nextafter(b, math.inf),
                    math.nextafter(b, -math.inf)]
    return out


# ---------------------------------------------------------------- edits
@dataclasses.dataclass
class Edit:
    """One edit and the dotted keys an error about it may name."""

    what: str
    names: tuple[str, ...]


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((*prefix, i))
            out += _paths(v, (*prefix, i))
    return out


def _dotted(path: tuple[Any, ...]) -> str:
    """The key an error names for a path: list indices dropped (``safety.workspace_min_m[1]`` names the key)."""
    return ".".join(str(p) for p in path if not isinstance(p, int))


def _get(node: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        node = node[p]
    return node


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    node = data
    parts = dotted.split(".")
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def _typo(draw: st.DrawFn, key: str) -> str:
    kind = draw(st.sampled_from(["drop", "double", "swap", "case", "dash", "space"]))
    i = draw(st.integers(0, max(0, len(key) - 1)))
    if kind == "drop" and len(key) > 1:
        return key[:i] + key[i + 1:]
    if kind == "double":
        return key[:i] + key[i] + key[i:]
    if kind == "swap" and len(key) > 2:
        j = min(i + 1, len(key) - 1)
        chars = list(key)
        chars[i], chars[j] = chars[j], chars[i]
        new = "".join(chars)
        if new != key:
            return new
    if kind == "case":
        return key.upper()
    if kind == "dash":
        return key.replace("_", "-") if "_" in key else key + "-"
    return key + " "


@st.composite
def edited(draw: st.DrawFn) -> tuple[str, dict[str, Any], list[Edit]]:
    """A shipped profile's data with 1–3 random edits."""
    name = draw(st.sampled_from(sorted(SHIPPED_DATA)))
    data: dict[str, Any] = copy.deepcopy(SHIPPED_DATA[name]) or {}
    edits: list[Edit] = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "rename", "garbage", "boundary", "known_garbage", "extends", "section"]))
        paths = [p for p in _paths(data) if isinstance(_get(data, p[:-1]), dict)]
        if kind in ("delete", "rename", "garbage") and paths:
            path = draw(st.sampled_from(paths))
            parent = _get(data, path[:-1])
            key = path[-1]
            if kind == "delete":
                del parent[key]
                edits.append(Edit(f"deleted {_dotted(path)}", (_dotted(path[:-1]),) if len(path) > 1 else ()))
            elif kind == "rename":
                new = _typo(draw, str(key))
                parent[new] = parent.pop(key)
                edits.append(Edit(f"renamed {_dotted(path)} to {new!r}", (_dotted((*path[:-1], new)),)))
            else:
                parent[key] = draw(garbage)
                edits.append(Edit(f"set {_dotted(path)} to garbage", (_dotted(path),)))
        elif kind == "boundary":
            key = draw(st.sampled_from([k for k in KEYS if _base(k.tp) in (int, float)]))
            _set(data, key.dotted, draw(st.sampled_from(_boundaries(key))))
            edits.append(Edit(f"boundary value for {key.dotted}", (key.dotted,)))
        elif kind == "known_garbage":
            key = draw(st.sampled_from(KEYS))
            _set(data, key.dotted, draw(garbage))
            edits.append(Edit(f"garbage for {key.dotted}", (key.dotted,)))
        elif kind == "section":
            section = draw(st.sampled_from(["camera", "perception", "mapping", "planner", "robot", "safety", "run",
                                            *SECTIONS]))
            _set(data, section, draw(garbage))
            edits.append(Edit(f"garbage for section {section}", (section,)))
        else:
            data["extends"] = draw(st.one_of(
                st.sampled_from(["robst", "raw", "vg", "does-not-exist", "", "missing.yaml", "/", "\x00", "a" * 300,
                                 name]),
                garbage))
            edits.append(Edit("extends edited", ("extends",)))
    return name, data, edits


def assert_valid_or_names_the_key(load: typing.Callable[[], Profile], edits: list[Edit]) -> None:
    """``load()`` gives a Profile, or a ConfigError naming one of the edited keys; anything else fails."""
    try:
        profile = load()
    except ConfigError as exc:
        message = exc.one_line()
        assert "\n" not in message
        names = [n for e in edits for n in e.names if n]
        forms = [f for n in names for f in (n, repr(n)[1:-1])]  # messages quote keys with repr
        assert any(re.search(rf"(?<![\w.]){re.escape(f)}(?![\w])", message) for f in forms), (
            f"{message!r} names none of {names} ({'; '.join(e.what for e in edits)})")
        return
    assert isinstance(profile, Profile)


# ---------------------------------------------------------------- the properties
@fuzz_settings(200)
@given(case=edited())
def test_edited_shipped_data_is_valid_or_names_the_key(case: tuple[str, dict[str, Any], list[Edit]]) -> None:
    _, data, edits = case
    data.pop("extends", None)  # profile_from_dict ignores extends (a stored profile is already resolved)
    assert_valid_or_names_the_key(lambda: profile_from_dict(data), [e for e in edits if e.names != ("extends",)]
                                  or [Edit("none", ("",))])


@fuzz_settings(100)
@given(case=edited())
def test_edited_shipped_files_load_or_name_the_key(case: tuple[str, dict[str, Any], list[Edit]],
                                                   tmp_path_factory: pytest.TempPathFactory) -> None:
    name, data, edits = case
    folder = tmp_path_factory.mktemp("prof")
    for other in SHIPPED:  # so that `extends: raw` finds its sibling
        (folder / other.name).write_bytes(other.read_bytes())
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")
    assert_valid_or_names_the_key(lambda: load_profile(str(path)), edits)


_override_key = st.one_of(st.sampled_from([k.dotted for k in KEYS]), st.sampled_from(SECTIONS), _text)
_override_value = st.one_of(st.sampled_from(["1", "-1", "1e400", "nan", "[1, 2", "{a: 1}", "", "~", "true", "x"]),
                            garbage.map(lambda v: yaml.safe_dump(v, default_flow_style=True).strip()))


def _prefixes(key: str) -> tuple[str, ...]:
    parts = [p for p in key.strip().split(".") if p]
    return tuple(".".join(parts[: i + 1]) for i in range(len(parts)))


@fuzz_settings(200)
@example(profile="raw", sets=[("0.0", "1")])
@given(profile=st.sampled_from(sorted(SHIPPED_DATA)), sets=st.lists(st.tuples(_override_key, _override_value),
                                                                     min_size=1, max_size=3))
def test_set_overrides_are_valid_or_name_the_key(profile: str, sets: list[tuple[str, str]]) -> None:
    overrides = [f"{k}={v}" for k, v in sets]
    # an unknown key is named where it stops being valid: any leading part of the dotted key
    edits = [Edit(o, _prefixes(o.partition("=")[0]) or ("--set",)) for o in overrides]
    assert_valid_or_names_the_key(lambda: load_profile(profile, overrides), [*edits, Edit("--set", ("--set",))])


@fuzz_settings(100)
@given(name=st.sampled_from(sorted(SHIPPED_DATA)), cut=st.floats(0.0, 1.0), flips=st.lists(st.integers(0, 10**6),
                                                                                            max_size=4),
       encoding=st.sampled_from(["utf-8", "utf-16", "latin-1", "utf-8-sig"]))
def test_damaged_files_are_a_config_error_or_valid(name: str, cut: float, flips: list[int], encoding: str,
                                                   tmp_path_factory: pytest.TempPathFactory) -> None:
    text = (REPO / "profiles" / f"{name}.yaml").read_text(encoding="utf-8") + "name: «fuzzé»\n"
    raw = bytearray(text.encode(encoding, errors="replace"))
    raw = raw[: int(len(raw) * cut)]
    for f in flips:
        if raw:
            raw[f % len(raw)] ^= 1 << (f % 8)
    path = tmp_path_factory.mktemp("damaged") / f"{name}.yaml"
    path.write_bytes(bytes(raw))
    try:
        assert isinstance(load_profile(str(path)), Profile)
    except ConfigError as exc:
        assert "\n" not in exc.one_line()


# ---------------------------------------------------------------- every numeric key at its limits
NUMERIC = [k for k in KEYS if _base(k.tp) in (int, float)]
CROSS_CHECKED = {"robot.sim_latency_s", "robot.servoj_lookahead_s",
                 "perception.crop.min_depth_m", "perception.crop.max_depth_m", "safety.singularity_slow_from",
                 "safety.singularity_halt_at", "mapping.smoothing.predict_min_speed_m_s",
                 "mapping.smoothing.predict_full_speed_m_s"}


def _inside(key: Key, value: float) -> bool:
    lo, hi, gt = key.meta.get("lo"), key.meta.get("hi"), key.meta.get("gt")
    return not ((lo is not None and value < lo) or (hi is not None and value > hi) or (gt is not None and value <= gt))


@pytest.mark.parametrize("key", NUMERIC, ids=[k.dotted for k in NUMERIC])
def test_every_numeric_key_accepts_its_range_and_refuses_beyond_it(key: Key) -> None:
    for value in _boundaries(key):
        expect_ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                     and _inside(key, value) and (_base(key.tp) is float or isinstance(value, int)))
        try:
            profile = profile_from_dict(_nested(key.dotted, value))
        except ConfigError as exc:
            assert key.dotted in exc.one_line(), exc.one_line()
            assert not expect_ok or key.dotted in CROSS_CHECKED, f"{key.dotted}={value!r} refused: {exc.one_line()}"
            continue
        assert expect_ok, f"{key.dotted}={value!r} accepted"
        got = profile.to_dict()
        for part in key.dotted.split("."):
            got = got[part]
        assert got == value


def _nested(dotted: str, value: Any) -> dict[str, Any]:
    data: dict[str, Any] = {}
    _set(data, dotted, value)
    return data


# ---------------------------------------------------------------- hand-picked cases
@pytest.mark.parametrize(("data", "named"), [
    ([1, 2, 3], "a profile must be a mapping"),
    ("robust", "a profile must be a mapping"),
    ({"perception": {"crop": {"max_depth_m": 10**400}}}, "perception.crop.max_depth_m"),
    ({"robot": {"control_period_s": -(10**400)}}, "robot.control_period_s"),
    ({"safety": {"workspace_max_m": [0.8, 0.8, 0.01]}}, "safety.workspace_max_m"),
    ({1: {"a": 1}}, "'1'"),
    ({"perception": {("a", "b"): 1}}, "perception"),
])
def test_hand_picked_data_names_the_key(data: Any, named: str) -> None:
    with pytest.raises(ConfigError) as info:
        profile_from_dict(data)
    assert named in info.value.one_line()


@pytest.mark.parametrize(("extends", "named"), [
    ("robst", "extends"), ("does-not-exist", "extends"), ("missing.yaml", "extends"), ("\x00", "extends"),
    ("a" * 300, "extends"), (["raw"], "extends"), ("self", "extends"),
])
def test_a_wrong_extends_names_extends(extends: Any, named: str, tmp_path: Path) -> None:
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"extends": "mine" if extends == "self" else extends}), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_profile(str(path))
    assert named in info.value.one_line()


@pytest.mark.parametrize(("text", "named"), [
    ("camera:\n  seed: " + "9" * 5000 + "\n", "not a usable profile"),  # beyond Python's int → str digit limit
    ("camera: " + "[" * 3000 + "]" * 3000 + "\n", "not a usable profile"),  # nesting deeper than the recursion limit
    ("perception: &p {crop: *p}\n", "perception.crop"),  # a section that contains itself
])
def test_pathological_yaml_is_a_config_error(text: str, named: str, tmp_path: Path) -> None:
    path = tmp_path / "odd.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_profile(str(path))
    assert named in info.value.one_line()
    assert len(info.value.one_line()) < 400


def test_overrides_leave_their_input_alone() -> None:
    data = {"perception": {"crop": {"min_depth_m": 0.5}}}
    assert profile_from_dict(data, ["perception.crop.min_depth_m=0.7"]).perception.crop.min_depth_m == 0.7
    assert data == {"perception": {"crop": {"min_depth_m": 0.5}}}
    with pytest.raises(ConfigError, match=r"camera\.seed"):
        profile_from_dict(data, ["camera.seed=" + "1" * 5000])  # YAML cannot even parse it as an int


def test_every_shipped_profile_loads() -> None:
    assert {p.stem for p in SHIPPED} <= set(list_profiles())
    for path in SHIPPED:
        assert isinstance(load_profile(str(path)), Profile)


# ---------------------------------------------------------------- through the CLI
@pytest.mark.parametrize(("content", "named"), [
    ("perception:\n  voxl: {enabled: true}\n", "perception.voxl"),
    ("robot:\n  control_period_s: fast\n", "robot.control_period_s"),
    ("extends: robst\n", "extends"),
    (b"\xff\xfe\x00garbage", "profile"),
])
def test_profiles_check_prints_one_line_and_exits_1(content: str | bytes, named: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    proc = run_follow("profiles", "check", str(path))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert named in lines[0]

