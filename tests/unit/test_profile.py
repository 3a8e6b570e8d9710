"""Profiles: strict loading, nearest-key suggestions, ranges, extends and --set."""

from __future__ import annotations

from pathlib import Path

import pytest

from follow.errors import ConfigError
from follow.profile import list_profiles, load_profile, profile_from_dict

SHIPPED = ("raw", "vg", "vg_sor", "vg_ror_sor", "robust", "hands")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_profiles_load(name: str) -> None:
    prof = load_profile(name)
    assert prof.name == name
    assert prof.description


def test_all_profile_files_load() -> None:
    for name, path in list_profiles().items():
        assert load_profile(str(path)).name == name


def test_vg_sor_is_the_thesis_chain() -> None:
    p = load_profile("vg_sor").perception
    assert (p.voxel.enabled, p.voxel.leaf_m) == (True, 0.01)
    assert (p.sor.enabled, p.sor.k, p.sor.std_mul) == (True, 25, 1.0)
    assert not p.ror.enabled
    assert load_profile("vg_sor").mapping.deadband_m == 0.01


def test_unknown_key_names_dotted_path_and_nearest() -> None:
    with pytest.raises(ConfigError) as e:
        profile_from_dict({"perception": {"sor": {"meank": 25}}})
    assert "perception.sor.meank" in str(e.value)
    with pytest.raises(ConfigError, match=r"did you mean 'perception\.sor'"):
        profile_from_dict({"perception": {"sro": {"k": 3}}})


def test_wrong_type_and_range_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"perception\.sor\.k: expected an integer"):
        profile_from_dict({"perception": {"sor": {"k": "many"}}})
    with pytest.raises(ConfigError, match=r"robot\.servoj_lookahead_s.*allowed: >= 0.03 and <= 0.2"):
        profile_from_dict({"robot": {"servoj_lookahead_s": 0.5}})
    with pytest.raises(ConfigError, match="not allowed"):
        profile_from_dict({"planner": {"type": "moveit"}})
    with pytest.raises(ConfigError, match="finite"):
        profile_from_dict({"safety": {"max_tcp_speed_m_s": float("nan")}})


def test_cross_field_check() -> None:
    with pytest.raises(ConfigError, match="min_depth_m"):
        profile_from_dict({"perception": {"crop": {"min_depth_m": 2.0, "max_depth_m": 1.0}}})


def test_set_overrides_and_extends(tmp_path: Path) -> None:
    child = tmp_path / "mine.yaml"
    child.write_text("extends: vg_sor\ndescription: mine\nperception:\n  sor: {k: 40}\n")
    prof = load_profile(str(child), ["perception.sor.std_mul=2.5", "mapping.deadband_m=0"])
    assert prof.perception.sor.k == 40
    assert prof.perception.sor.std_mul == 2.5
    assert prof.perception.voxel.leaf_m == 0.01  # inherited
    assert prof.mapping.deadband_m == 0.0
    with pytest.raises(ConfigError, match=r"unknown profile key 'perception\.sor\.kk'"):
        load_profile(str(child), ["perception.sor.kk=1"])


def test_extends_cycle_and_bad_yaml(tmp_path: Path) -> None:
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("extends: b\n")
    b.write_text("extends: a\n")
    with pytest.raises(ConfigError, match="loops"):
        load_profile(str(a))
    bad = tmp_path / "bad.yaml"
    bad.write_text("perception: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_profile(str(bad))


def test_unknown_profile_name_suggests() -> None:
    with pytest.raises(ConfigError, match="did you mean 'vg_sor'"):
        load_profile("vg_sr")


def test_resolved_profile_round_trips() -> None:
    prof = load_profile("robust")
    again = profile_from_dict(prof.to_dict())
    assert again == prof
