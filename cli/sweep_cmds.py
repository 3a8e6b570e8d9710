"""`follow sweep` and `follow tune`: parse, build the spec, call follow.sweep, render the ranking."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from cli.options import FLAG, Command, JsonOpt, Objective, ProfileOpt, SetOpt, choices
from cli.render import console, print_json, progress_bar

RecordingsArg = Annotated[list[Path], typer.Argument(metavar="RECORDING", help="Recordings (MCAP or bags), each "
                                                     "with REC.ref.csv beside it or --ref-topic.")]
OutputOpt = Annotated[Path, typer.Option("--output", "-o", metavar="DIR",
                                         help="The sweep folder (results.csv, summary.csv, best.yaml).")]
JobsOpt = Annotated[int | None, typer.Option("--jobs", "-j", metavar="N",
                                             help="Local worker processes (default: the CPU count).")]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", metavar="tcp://HOST:PORT",
    help="A Dask scheduler: run the units on its workers (pip install 'follow\\[sweep]').")]
ResumeOpt = Annotated[bool, typer.Option("--resume", metavar=FLAG,
                                         help="Finish the sweep in -o DIR: skip its finished units.")]
RefTopicOpt = Annotated[str | None, typer.Option("--ref-topic", metavar="TOPIC",
                                                 help="PoseStamped reference topic inside each recording.")]
KeepRunsOpt = Annotated[bool, typer.Option("--keep-runs", metavar=FLAG,
                                           help="Keep every run MCAP in DIR/runs/ (default: deleted).")]
ObjectiveOpt = Annotated[Objective, typer.Option(
    "--objective", metavar="OBJECTIVE",
    help=f"Ranking, at each configuration's worst recording: {choices(Objective)}. worst_accuracy_pct (the default): "
         "the worst axis; still_*: the arm where the reference rests (TCP path mm/s, largest peak-to-peak mm); "
         "target_*: jumps of the target, targets without a hand, frames with a hand that got one; accuracy and "
         "stillness together: rmse_still_mm = rmse_mm + still_p2p_mm (both mm), accuracy_still_pct = "
         "worst_accuracy_pct − 0.05 × still_path_mm_s (a recording without a rest window adds no stillness term). "
         "A configuration without the value ranks last.")]


def sweep_cmd(
    recordings: RecordingsArg,
    output: OutputOpt,
    profile: ProfileOpt = "robust",
    grid: Annotated[list[str] | None, typer.Option(
        "--grid", metavar="KEY=V1,V2,...",
        help="Sweep a profile key over these values (repeatable; the product is run).")] = None,
    random: Annotated[int, typer.Option("--random", metavar="N",
                                        help="Random search: this many samples of the --range keys.")] = 0,
    ranges: Annotated[list[str] | None, typer.Option(
        "--range", metavar="KEY=LO:HI", help="A key's range for --random (integers when both ends are).")] = None,
    seed: Annotated[int, typer.Option("--seed", metavar="N", help="Seed of the random search.")] = 0,
    overrides: SetOpt = None,
    jobs: JobsOpt = None,
    scheduler: SchedulerOpt = None,
    resume: ResumeOpt = False,
    ref_topic: RefTopicOpt = None,
    keep_runs: KeepRunsOpt = False,
    objective: ObjectiveOpt = Objective.worst_accuracy_pct,
    as_json: JsonOpt = False,
) -> None:
    """Replay every configuration (profile + grid / random overrides) on every recording; rank them."""
    from follow.sweep import SweepSpec, open_executor, parse_grid, parse_range, run_sweep

    spec = SweepSpec(recordings=tuple(str(r) for r in recordings), profile=profile, grid=parse_grid(grid or []),
                     ranges=tuple(parse_range(r) for r in ranges or []), random=random, seed=seed, ref_topic=ref_topic,
                     overrides=tuple(overrides or ()), objective=objective.value)
    with open_executor(jobs, scheduler) as executor, progress_bar("sweeping", not as_json) as update:
        summary = run_sweep(spec, output, executor, resume=resume, keep_runs=keep_runs, progress=update)
    _render(summary, as_json)


def tune_cmd(
    recordings: RecordingsArg,
    output: OutputOpt,
    params: Annotated[list[str], typer.Option("--param", metavar="KEY=LO:HI", help="A key to tune (repeatable).")],
    trials: Annotated[int, typer.Option("--trials", metavar="N",
                                        help="Number of trials in all (a resume counts the earlier ones).")] = 20,
    profile: ProfileOpt = "robust",
    seed: Annotated[int, typer.Option("--seed", metavar="N", help="Seed of the sampler (TPE).")] = 0,
    batch: Annotated[int, typer.Option("--batch", metavar="N", help="Trials asked at once and run in parallel (part "
                                       "of the spec: the same batch and seed give the same trials).")] = 4,
    overrides: SetOpt = None,
    jobs: JobsOpt = None,
    scheduler: SchedulerOpt = None,
    resume: ResumeOpt = False,
    ref_topic: RefTopicOpt = None,
    objective: ObjectiveOpt = Objective.worst_accuracy_pct,
    as_json: JsonOpt = False,
) -> None:
    """Tune profile keys with Optuna (TPE); each trial is replayed on every recording; best.yaml is the winner."""
    from follow.sweep import SweepSpec, open_executor, parse_range
    from follow.sweep.tune import run_tune

    spec = SweepSpec(recordings=tuple(str(r) for r in recordings), profile=profile,
                     ranges=tuple(parse_range(p, "--param") for p in params), random=trials, seed=seed,
                     ref_topic=ref_topic, overrides=tuple(overrides or ()), objective=objective.value)
    with open_executor(jobs, scheduler) as executor, progress_bar("tuning", not as_json) as update:
        summary = run_tune(spec, output, executor, batch=batch, resume=resume, progress=update)
    _render(summary, as_json)


def _cell(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _render(summary: Any, as_json: bool) -> None:
    from follow.sweep import SweepError

    if as_json:
        print_json(summary.to_dict())
    else:
        spec = summary.spec
        table = Table(title=f"{len(summary.configurations)} configuration(s) × {len(spec.recordings)} recording(s) "
                            f"on {summary.executor}; ranked by {spec.objective} at the worst recording")
        short = [k.rsplit(".", 1)[-1] for k in spec.keys]
        heads = short if len(set(short)) == len(short) else spec.keys
        for col in ("rank", *heads, "objective", "worst axis %", "X %", "Y %", "Z %", "RMSE mm", "lag ms",
                    "still path mm/s", "still p2p mm", "jumps %", "ok"):
            table.add_column(col, justify="right")
        for c in summary.configurations[:20]:
            m = c.mean
            jumps = m.get("target_jump_fraction")
            table.add_row(str(c.rank), *(c.overrides.get(k, "") for k in spec.keys), _cell(c.objective, 3),
                          _cell(c.worst["worst_accuracy_pct"]), _cell(m["accuracy_x_pct"]), _cell(m["accuracy_y_pct"]),
                          _cell(m["accuracy_z_pct"]), _cell(m["rmse_mm"]), _cell(m["lag_ms"], 1),
                          _cell(m.get("still_path_mm_s"), 1), _cell(m.get("still_p2p_mm")),
                          _cell(jumps * 100 if jumps is not None else None, 1), f"{c.ok}/{c.ok + c.failed}")
        table.caption = ("X/Y/Z %, RMSE, lag, stillness at rest and jumps: means over the recordings (— : none had a rest "
                         "window or a target stream); worst axis: the lowest axis of any recording")
        console.print(table)
        console.print(f"ran {summary.ran} unit(s), {summary.resumed} from the journal; wrote "
                      + ", ".join(str(p) for k, p in summary.files.items() if k != "journal"))
    if summary.failed:
        raise SweepError(f"{summary.failed} of {summary.units} unit(s) failed (status and error in "
                         f"{summary.files['results']})", "fix them and rerun with --resume: only those run again")


def register(app: typer.Typer) -> None:
    """Add the `sweep` and `tune` commands to the app."""
    app.command("sweep", cls=Command)(sweep_cmd)
    app.command("tune", cls=Command)(tune_cmd)
