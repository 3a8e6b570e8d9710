"""`follow tune`: Optuna (TPE) over profile keys, its trials run as sweep units on the same executors.

Trials are asked and told by this driver only, in trial order, a batch at a time (the batch size is part of the spec),
so a seed gives the same trials whatever the executor or worker count. The study lives in ``DIR/tune.db`` (SQLite,
written by the driver only); the units in the sweep journal. A resumed tune re-runs the trials that were in flight
(their units already in the journal are not re-run) and continues up to the trial count; the sampler's random state
is not stored, so the trials after a resume differ from those of an uninterrupted run with the same seed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from follow.errors import ConfigError
from follow.sweep.core import JOURNAL, Journal, Progress, SweepSummary, build_tasks, execute, finish, prepare_dir, write_results
from follow.sweep.executors import Executor
from follow.sweep.spec import OBJECTIVES, SweepSpec, configuration_profile, freeze, missing_extra

STUDY = "follow-tune"
STORAGE = "tune.db"


def run_tune(spec: SweepSpec, out_dir: str | Path, executor: Executor, *, batch: int = 4, resume: bool = False,
             progress: Progress | None = None) -> SweepSummary:
    """Tune ``spec.ranges`` over ``spec.random`` trials; each trial is scored by ``spec.objective`` at its worst
    recording. Writes the sweep files (``results.csv`` rows per trial × recording, ``summary.csv``, ``best.yaml``)."""
    try:
        import optuna
    except ImportError:
        raise missing_extra("follow tune (Optuna)") from None
    if not spec.ranges:
        raise ConfigError("follow tune needs at least one --param KEY=LO:HI", "e.g. --param mapping.smoothing.predict_s=0:0.05")
    if batch < 1:
        raise ConfigError(f"--batch {batch} must be at least 1", "e.g. --batch 4")
    out = Path(out_dir)
    spec = replace(spec, recordings=tuple(str(Path(r).resolve()) for r in spec.recordings), tune_batch=batch)
    frozen, _ = freeze(spec)
    prepare_dir(out, frozen, resume)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    maximize = OBJECTIVES[frozen.objective]
    dists: dict[str, Any] = {
        r.key: optuna.distributions.IntDistribution(int(r.lo), int(r.hi)) if r.integer
        else optuna.distributions.FloatDistribution(r.lo, r.hi) for r in frozen.ranges}
    study = optuna.create_study(study_name=STUDY, storage=f"sqlite:///{out / STORAGE}", load_if_exists=True,
                                direction="maximize" if maximize else "minimize",
                                sampler=optuna.samplers.TPESampler(seed=frozen.seed))
    journal = Journal(out / JOURNAL)
    n_trials, n_recs = frozen.random, len(frozen.recordings)
    ran = 0

    def texts(params: dict[str, Any]) -> dict[str, str]:
        return {k: repr(params[k]) for k in dists}

    try:
        while True:
            trials = study.get_trials(deepcopy=False)
            todo = [(t.number, t.params) for t in trials if t.state == optuna.trial.TrialState.RUNNING]
            if not todo:
                n_new = min(batch, n_trials - len(trials))
                if n_new <= 0:
                    break
                todo = [(t.number, t.params) for t in (study.ask(dists) for _ in range(n_new))]
            overrides = {number: texts(params) for number, params in todo}
            profiles = [configuration_profile(frozen, tuple(overrides[n].items())) for n, _ in todo]
            entries = journal.read()
            tasks = [t for t in build_tasks(frozen, profiles, out, False, [n for n, _ in todo])
                     if entries.get(t.key, {}).get("status") != "ok"]
            done = sum(1 for e in entries.values() if e.get("status") == "ok")
            execute(executor, tasks, journal, overrides, progress, done_before=done, total=n_trials * n_recs)
            ran += len(tasks)
            results = {r.index: r for r in write_results(out, frozen, journal.read(), overrides)}
            for number, _ in todo:  # told in trial order: reproducible
                value = results[number].objective
                if value is None:
                    study.tell(number, state=optuna.trial.TrialState.FAIL)
                else:
                    study.tell(number, value)
    finally:
        journal.close()
    everything = {t.number: texts(t.params) for t in study.get_trials(deepcopy=False)}
    return finish(out, frozen, everything, executor.name, ran)
