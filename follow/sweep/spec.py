"""The frozen description of a sweep: recordings, base profile, grid / random ranges; its configurations.

A configuration is the base profile with ``--set``-style overrides. Every configuration is built and validated
(``follow.profile``) before any work starts, so a wrong key fails in one line naming the key and its nearest valid
one, not after an hour of replays.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from follow.errors import ConfigError, FollowError, RecordingError
from follow.profile import Profile, load_profile

SPEC_VERSION = 1
# objective name → True when larger is better; a configuration's score is its worst recording
OBJECTIVES: dict[str, bool] = {
    "worst_accuracy_pct": True, "accuracy_x_pct": True, "accuracy_y_pct": True, "accuracy_z_pct": True,
    "rmse_mm": False, "lag_ms": False, "peak_tcp_speed_m_s": False,
    # what a person sees (results.csv's columns of the same names; no value, hence no score, without a rest window
    # or a target stream)
    "still_path_mm_s": False, "still_p2p_mm": False, "target_jump_fraction": False,
    "target_frames_without_hand": False, "target_coverage": True,
    # accuracy and stillness together (follow.sweep.core.combined_metrics): a recording without a rest window
    # adds no stillness term
    "rmse_still_mm": False, "accuracy_still_pct": True,
}
# accuracy_still_pct: percentage points of worst-axis accuracy one mm/s of TCP path at rest costs
STILL_PATH_COST_PCT_PER_MM_S = 0.05


class SweepError(FollowError):
    """A sweep cannot start or finish as asked (output folder, resume, cluster, missing extra, failed units)."""


def missing_extra(what: str) -> SweepError:
    """The one-line error for a feature of the optional ``sweep`` extra (Dask, Optuna) that is not installed."""
    return SweepError(f"{what} needs the optional sweep dependencies (dask, distributed, optuna), which are not installed",
                      "pip install 'follow[sweep]'")


@dataclass(frozen=True)
class ParamRange:
    """A numeric interval for random search or tuning: ``lo`` ≤ value ≤ ``hi`` (integers when both ends are)."""

    key: str
    lo: float
    hi: float
    integer: bool = False


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs. Frozen: ``DIR/sweep.yaml`` stores it and ``--resume`` compares it.

    Attributes:
        recordings: absolute paths of the recordings (a shared path when the workers are on other machines).
        profile: the base profile, name or path.
        grid: (dotted key, value texts) pairs; the configurations are their product, first key slowest.
        ranges: intervals sampled ``random`` times with ``seed`` (random search), crossed with the grid.
        random: number of random samples (0: grid only).
        seed: seed of the random search.
        ref_topic: PoseStamped topic of the reference inside each recording (None: ``REC.ref.csv`` beside it).
        overrides: ``--set`` overrides applied to every configuration before the swept ones.
        objective: the ranking column (:data:`OBJECTIVES`), taken at the worst recording of a configuration.
        tune_batch: 0 for a sweep; for `follow tune`, the trials asked at once (``random`` is then the trial count).
    """

    recordings: tuple[str, ...]
    profile: str = "robust"
    grid: tuple[tuple[str, tuple[str, ...]], ...] = ()
    ranges: tuple[ParamRange, ...] = ()
    random: int = 0
    seed: int = 0
    ref_topic: str | None = None
    overrides: tuple[str, ...] = ()
    objective: str = "worst_accuracy_pct"
    tune_batch: int = 0
    profiles_sha256: str = field(default="")

    @property
    def keys(self) -> list[str]:
        """The swept keys, in column order."""
        return [k for k, _ in self.grid] + [r.key for r in self.ranges]

    def configurations(self) -> list[tuple[tuple[str, str], ...]]:
        """Each configuration as its (key, value text) overrides, in the order rows are numbered."""
        grid = [[(k, v) for v in values] for k, values in self.grid]
        points: list[tuple[tuple[str, str], ...]] = [tuple(p) for p in itertools.product(*grid)] if grid else [()]
        if not self.ranges:
            return points
        rng = np.random.default_rng(self.seed)
        samples: list[tuple[tuple[str, str], ...]] = []
        for _ in range(max(self.random, 1)):
            sample = []
            for r in self.ranges:
                value = int(rng.integers(int(r.lo), int(r.hi) + 1)) if r.integer else float(rng.uniform(r.lo, r.hi))
                sample.append((r.key, repr(value)))
            samples.append(tuple(sample))
        return [p + s for p in points for s in samples]

    def to_dict(self) -> dict[str, Any]:
        """Plain data (what ``sweep.yaml`` holds)."""
        return {
            "version": SPEC_VERSION, "recordings": list(self.recordings), "profile": self.profile,
            "grid": {k: list(v) for k, v in self.grid},
            "ranges": {r.key: {"lo": r.lo, "hi": r.hi, "integer": r.integer} for r in self.ranges},
            "random": self.random, "seed": self.seed, "ref_topic": self.ref_topic, "overrides": list(self.overrides),
            "objective": self.objective, "tune_batch": self.tune_batch, "profiles_sha256": self.profiles_sha256,
        }

    def to_yaml(self) -> str:
        """``sweep.yaml`` text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SweepSpec:
        """The inverse of :meth:`to_dict`."""
        return SweepSpec(
            recordings=tuple(data["recordings"]), profile=data["profile"],
            grid=tuple((k, tuple(v)) for k, v in (data.get("grid") or {}).items()),
            ranges=tuple(ParamRange(k, float(v["lo"]), float(v["hi"]), bool(v["integer"]))
                         for k, v in (data.get("ranges") or {}).items()),
            random=int(data.get("random", 0)), seed=int(data.get("seed", 0)), ref_topic=data.get("ref_topic"),
            overrides=tuple(data.get("overrides") or ()), objective=data.get("objective", "worst_accuracy_pct"),
            tune_batch=int(data.get("tune_batch", 0)), profiles_sha256=data.get("profiles_sha256", ""))


def parse_grid(texts: list[str]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """``KEY=V1,V2,...`` options → (key, values) pairs; malformed or repeated keys are a :class:`ConfigError`."""
    out: list[tuple[str, tuple[str, ...]]] = []
    for text in texts:
        key, eq, raw = text.partition("=")
        key = key.strip()
        values = tuple(v.strip() for v in raw.split(","))
        if not eq or not key or any(not v for v in values):
            raise ConfigError(f"--grid {text!r}: expected KEY=V1,V2,... with no empty value",
                              "e.g. --grid mapping.smoothing.predict_s=0,0.015,0.03")
        if key in [k for k, _ in out]:
            raise ConfigError(f"--grid {key} is given twice", "give all its values in one --grid KEY=V1,V2,...")
        out.append((key, values))
    return tuple(out)


def parse_range(text: str, option: str = "--range") -> ParamRange:
    """``KEY=LO:HI`` → :class:`ParamRange` (integer when both ends are integers); malformed → :class:`ConfigError`."""
    key, eq, raw = text.partition("=")
    lo_text, colon, hi_text = raw.partition(":")
    example = f"e.g. {option} mapping.smoothing.predict_s=0:0.05"
    if not eq or not key.strip() or not colon:
        raise ConfigError(f"{option} {text!r}: expected KEY=LO:HI", example)
    try:
        lo, hi = float(lo_text), float(hi_text)
    except ValueError:
        raise ConfigError(f"{option} {text!r}: LO and HI must be numbers", example) from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise ConfigError(f"{option} {text!r}: needs finite LO <= HI", example)
    integer = all(_is_int(t) for t in (lo_text, hi_text))
    return ParamRange(key.strip(), lo, hi, integer)


def _is_int(text: str) -> bool:
    try:
        int(text.strip())
    except ValueError:
        return False
    return True


def override_texts(overrides: tuple[tuple[str, str], ...]) -> list[str]:
    """(key, value) pairs → ``key=value`` override strings."""
    return [f"{k}={v}" for k, v in overrides]


def configuration_profile(spec: SweepSpec, config: tuple[tuple[str, str], ...]) -> Profile:
    """The validated profile of one configuration; a bad key or value names the swept option it came from."""
    try:
        return load_profile(spec.profile, [*spec.overrides, *override_texts(config)])
    except ConfigError as exc:
        swept = ", ".join(f"{k}={v}" for k, v in config)
        raise ConfigError(f"{exc.what} (in the configuration {swept})" if swept else exc.what, exc.fix) from None


def reference_for(recording: Path, ref_topic: str | None) -> Path | None:
    """The reference CSV beside ``recording`` (``X.mcap`` → ``X.ref.csv``), or None when ``ref_topic`` is used."""
    if ref_topic is not None:
        return None
    return recording.with_name(recording.name.removesuffix(recording.suffix) + ".ref.csv")


def check_recordings(spec: SweepSpec) -> None:
    """Refuse up front a recording that is missing or has no reference, in one line naming the fix."""
    from follow.formats.trajectories import load_trajectory

    for rec_text in spec.recordings:
        rec = Path(rec_text)
        if not rec.exists():
            raise RecordingError(f"recording {rec} does not exist", "give the path of an MCAP or bag recording")
        ref = reference_for(rec, spec.ref_topic)
        if ref is None:
            load_trajectory(rec, spec.ref_topic)  # raises a one-line RecordingError when the topic is absent
        elif not ref.exists():
            raise RecordingError(f"recording {rec} has no reference ({ref.name} is missing beside it)",
                                 "record it with `follow record` (which writes X.ref.csv beside X.mcap), put a t,x,y,z "
                                 "CSV there, or give --ref-topic TOPIC (a PoseStamped topic inside the recording)")


def freeze(spec: SweepSpec) -> tuple[SweepSpec, list[Profile]]:
    """Validate every configuration and the recordings; return the spec stamped with the hash of the resolved
    profiles (so an edited profile file also counts as a changed spec) and the profiles, one per configuration."""
    if spec.objective not in OBJECTIVES:
        raise ConfigError(f"objective {spec.objective!r} is unknown", f"use one of {', '.join(OBJECTIVES)}")
    if not spec.recordings:
        raise ConfigError("no recording given", "give one or more recordings: follow sweep REC.mcap ...")
    if spec.ranges and spec.random < 1:
        raise ConfigError("--range needs --random N (the number of random samples)", "e.g. --random 8 --seed 1")
    if spec.random and not spec.ranges:
        raise ConfigError("--random N needs at least one --range KEY=LO:HI", "e.g. --range mapping.smoothing.predict_s=0:0.05")
    keys = spec.keys
    if len(set(keys)) != len(keys):
        raise ConfigError("a key is both in --grid and --range", "sweep each key one way")
    for r in spec.ranges:  # both ends must be valid values
        for end in (r.lo, r.hi):
            configuration_profile(spec, ((r.key, repr(int(end) if r.integer else end)),))
    profiles = [configuration_profile(spec, c) for c in spec.configurations()]
    check_recordings(spec)
    digest = hashlib.sha256(json.dumps([p.to_dict() for p in profiles], sort_keys=True).encode()).hexdigest()
    return replace(spec, profiles_sha256=digest), profiles
