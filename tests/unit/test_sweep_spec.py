"""Sweep parsing, configurations, the journal and the local pool's failure policy (no replays here)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from follow.errors import ConfigError, RecordingError
from follow.sweep import LocalPool, SweepSpec, parse_grid, parse_range
from follow.sweep.core import Journal, fmt
from follow.sweep.executors import WorkerLostError
from follow.sweep.spec import check_recordings, freeze


def test_grid_product_first_key_slowest() -> None:
    spec = SweepSpec(recordings=("x",), grid=parse_grid(["a.b=1,2", "c.d=x,y,z"]))
    configs = spec.configurations()
    assert len(configs) == 6
    assert configs[0] == (("a.b", "1"), ("c.d", "x"))
    assert configs[1] == (("a.b", "1"), ("c.d", "y"))
    assert configs[3] == (("a.b", "2"), ("c.d", "x"))
    assert spec.keys == ["a.b", "c.d"]


@pytest.mark.parametrize("text", ["nokey", "=1,2", "a.b=", "a.b=1,,2"])
def test_malformed_grid_is_one_config_error(text: str) -> None:
    with pytest.raises(ConfigError, match="expected KEY=V1,V2"):
        parse_grid([text])


def test_repeated_grid_key_refused() -> None:
    with pytest.raises(ConfigError, match="given twice"):
        parse_grid(["a.b=1", "a.b=2"])


@pytest.mark.parametrize(("text", "message"), [("a.b=1", "KEY=LO:HI"), ("a.b=x:2", "must be numbers"),
                                               ("a.b=3:1", "LO <= HI"), ("a.b=0:inf", "finite")])
def test_malformed_range_refused(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_range(text)


def test_range_integer_and_random_reproducible() -> None:
    assert parse_range("perception.sor.k=10:40").integer
    assert not parse_range("mapping.smoothing.predict_s=0:0.05").integer
    spec = SweepSpec(recordings=("x",), ranges=(parse_range("mapping.smoothing.predict_s=0:0.05"),
                                                parse_range("perception.sor.k=10:40")), random=5, seed=3)
    a, b = spec.configurations(), SweepSpec(**spec.__dict__).configurations()
    assert a == b and len(a) == 5
    for config in a:
        values = dict(config)
        assert 0.0 <= float(values["mapping.smoothing.predict_s"]) <= 0.05
        assert 10 <= int(values["perception.sor.k"]) <= 40
    assert SweepSpec(**{**spec.__dict__, "seed": 4}).configurations() != a


def test_unknown_key_names_the_nearest_valid_one(tmp_path: Path) -> None:
    spec = SweepSpec(recordings=(str(tmp_path / "r.mcap"),), grid=parse_grid(["mapping.smothing.predict_s=0,0.01"]))
    with pytest.raises(ConfigError) as info:
        freeze(spec)
    line = info.value.one_line()
    assert "mapping.smothing" in line and "did you mean 'mapping.smoothing'" in line and "\n" not in line


def test_bad_value_refused_before_any_recording_is_read(tmp_path: Path) -> None:
    spec = SweepSpec(recordings=(str(tmp_path / "missing.mcap"),), grid=parse_grid(["mapping.smoothing.predict_s=0,5"]))
    with pytest.raises(ConfigError, match="predict_s"):
        freeze(spec)


def test_missing_reference_refused_naming_the_fix(tmp_path: Path) -> None:
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"x")
    with pytest.raises(RecordingError) as info:
        check_recordings(SweepSpec(recordings=(str(rec),)))
    assert "r.ref.csv" in info.value.one_line() and "--ref-topic" in info.value.one_line()
    with pytest.raises(RecordingError, match="does not exist"):
        check_recordings(SweepSpec(recordings=(str(tmp_path / "nope.mcap"),)))


def test_spec_round_trips_through_yaml() -> None:
    import yaml

    spec = SweepSpec(recordings=("/a.mcap", "/b.mcap"), grid=parse_grid(["a.b=1,2"]),
                     ranges=(parse_range("c.d=0:1"),), random=3, seed=7, overrides=("x.y=1",), tune_batch=2)
    assert SweepSpec.from_dict(yaml.safe_load(spec.to_yaml())) == spec


def test_journal_survives_a_line_cut_short(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    j = Journal(path)
    j.append({"unit": "0:0", "status": "ok", "metrics": {"rmse_mm": 0.1 + 0.2}})
    j.close()
    with path.open("a") as f:
        f.write('{"unit": "0:1", "stat')  # killed mid-line
    entries = Journal(path).read()
    assert list(entries) == ["0:0"] and entries["0:0"]["metrics"]["rmse_mm"] == 0.1 + 0.2
    j = Journal(path)
    j.append({"unit": "0:1", "status": "ok", "metrics": {}})
    j.close()
    assert sorted(Journal(path).read()) == ["0:0", "0:1"]


def test_numbers_are_repr_exact() -> None:
    assert fmt(0.1 + 0.2) == "0.30000000000000004" and float(fmt(1 / 3)) == 1 / 3
    assert fmt(None) == "" and fmt(60) == "60"


def _die_once(marker: str) -> int:
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(1)
    return 42


def _always_die(_: str) -> int:
    os._exit(1)


def _raise(_: str) -> int:
    raise ValueError("bad unit")


def test_pool_resubmits_unfinished_units_when_a_worker_dies(tmp_path: Path) -> None:
    tasks = [str(tmp_path / "m0"), str(tmp_path / "m1")]
    with LocalPool(1) as pool:
        results = dict(pool.run(_die_once, tasks))
    assert results == {tasks[0]: 42, tasks[1]: 42}
    assert pool.pool_starts >= 2


def test_pool_gives_up_after_bounded_attempts_and_passes_exceptions(tmp_path: Path) -> None:
    with LocalPool(1, max_attempts=2) as pool:
        [(_task, outcome)] = list(pool.run(_always_die, ["a"]))
    assert isinstance(outcome, WorkerLostError) and "2 attempts" in str(outcome)
    assert pool.pool_starts == 2
    with LocalPool(1) as pool:
        [(_task, outcome)] = list(pool.run(_raise, ["b"]))
    assert isinstance(outcome, ValueError) and str(outcome) == "bad unit"
