"""The `follow` command line: parse, build the config, call the library, render. No math, no devices here."""

from __future__ import annotations

import logging
import sys
import traceback
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from cli import import_cmds, live_cmds, perception_cmds, scene_cmds, sweep_cmds
from cli.grammar import CAMERA_METAVAR, ROBOT_METAVAR, camera_arg, parse_camera, parse_robot, robot_arg
from cli.options import (
    FLAG,
    Association,
    ColorFormat,
    Command,
    DepthFormat,
    DepthTopicOpt,
    ForceOpt,
    Group,
    JsonOpt,
    ProfileOpt,
    Scenario,
    ScenarioOpt,
    SetOpt,
    choices,
    resolve_profile,
)
from cli.render import (
    arm_delay_warning,
    comparison_table,
    console,
    err_console,
    evaluation_table,
    person_comparison_table,
    person_table,
    print_json,
    progress_bar,
    session_table,
    staged_progress,
)
from follow import __version__
from follow.errors import ConfigError, FollowError
from follow.evaluate import DEFAULT_MAX_DIFF_S

app = typer.Typer(cls=Group, add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Make a UR arm follow a fingertip seen by a depth camera; record, replay, evaluate.")
profiles_app = typer.Typer(cls=Group, no_args_is_help=True, help="List, show and check profiles.")
app.add_typer(profiles_app, name="profiles")

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        print(f"follow {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", metavar=FLAG, help="Show tracebacks and debug logs.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", metavar=FLAG, help="Show info logs.")] = False,
    version: Annotated[bool, typer.Option("--version", metavar=FLAG, callback=_version, is_eager=True,
                                          help="Print the version.")] = False,
) -> None:
    _state["debug"] = debug
    level = logging.DEBUG if debug else logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


@app.command("record", cls=Command)
def record_cmd(
    output: Annotated[Path, typer.Option("--output", "-o", metavar="FILE", help="The MCAP file to write.")],
    camera: Annotated[str, typer.Option("--camera", metavar=CAMERA_METAVAR, parser=camera_arg,
                                        help="The camera to record.")] = "synthetic",
    scenario: ScenarioOpt = None,
    duration: Annotated[float | None, typer.Option("--duration", metavar="SECONDS",
                                                   help="Seconds to record (scenario default).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", metavar="N", help="Synthetic noise seed.")] = None,
    depth_format: Annotated[DepthFormat | None, typer.Option(
        "--depth-format", metavar=choices(DepthFormat),
        help="raw: sensor_msgs/Image (default); rvl: lossless compressedDepth, ≈40 % smaller files.")] = None,
    color: Annotated[ColorFormat | None, typer.Option(
        "--color", metavar=choices(ColorFormat),
        help="kinect2: also record the registered colour, raw (bgra8 Image) or jpeg (CompressedImage).")] = None,
    reference_robot: Annotated[str | None, typer.Option(
        "--reference-robot", metavar="rtde://HOST",
        help="Log that robot's TCP pose (RTDE) into the recording as the reference.")] = None,
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Record a camera session to ROS 2 MCAP (+ OUT.ref.csv, the reference TCP path, for synthetic cameras)."""
    from follow.sessions.record import record_session

    extra = parse_camera(camera)
    if scenario is not None:
        extra.append(f"camera.scenario={scenario.value}")
    if duration is not None:
        extra.append(f"camera.duration_s={duration}")
    if seed is not None:
        extra.append(f"camera.seed={seed}")
    if depth_format is not None:
        extra.append(f"camera.depth_format={depth_format.value}")
    if color is not None:
        extra += ["camera.registered_color=true", f"camera.color_format={color.value}"]
    prof = resolve_profile(profile, overrides, extra)
    with progress_bar("recording", not as_json) as update:
        summary = record_session(prof, output, reference_robot=reference_robot, force=force, progress=update)
    if as_json:
        print_json(summary.to_dict())
        return
    console.print(f"wrote {summary.output} ({summary.frames} frames, {summary.duration_s:.1f} s, "
                  f"{summary.bytes_written / max(summary.frames, 1) / 1024:.0f} KiB/frame, "
                  f"{summary.dropped_frames} dropped)")
    if summary.reference:
        console.print(f"wrote {summary.reference} (reference TCP trajectory)")
    if summary.reference_poses is not None:
        console.print(f"logged {summary.reference_poses} TCP poses of {summary.reference_robot} (the reference)")


@app.command("replay", cls=Command)
def replay_cmd(
    recording: Annotated[Path, typer.Argument(metavar="RECORDING",
                                              help="A depth recording: ROS 2 MCAP, ROS 1 .bag or ROS 2 bag.")],
    output: Annotated[Path, typer.Option("--output", "-o", metavar="FILE", help="The run MCAP to write.")],
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    rate: Annotated[float | None, typer.Option("--rate", metavar="FACTOR",
                                               help="0: as fast as possible (default); 1.0: real time.")] = None,
    depth_topic: DepthTopicOpt = None,
    robot: Annotated[str, typer.Option(
        "--robot", metavar=ROBOT_METAVAR, parser=robot_arg,
        help="sim: simulated time (default); rtde://HOST: the live loop on a real UR, in real time.")] = "sim",
    move_to_start: Annotated[bool, typer.Option(
        "--move-to-start", metavar=FLAG,
        help="With --robot rtde://: first move the arm to robot.q_start_deg (slow moveJ).")] = False,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Send every frame through perception → mapping → planner → simulated UR5; write a run MCAP."""
    from follow.sessions.engine import replay

    extra = [f"run.rate={rate}"] if rate is not None else []
    if robot != "sim":
        from cli.live_cmds import finish, live_panel
        from follow.live.session import replay_live

        prof = resolve_profile(profile, overrides, [*extra, *parse_robot(robot)])
        with live_panel(not as_json) as status:
            live = replay_live(prof, recording, output, force=force, depth_topic=depth_topic, status=status,
                               move_to_start=move_to_start)
        finish(live, as_json, f"Replay with {prof.name} on {robot}")
        return
    if move_to_start:
        raise ConfigError("--move-to-start needs --robot rtde://HOST",
                          "the simulated replay always starts at robot.q_start_deg")
    prof = resolve_profile(profile, overrides, extra)
    with progress_bar("replaying", not as_json) as update:
        summary = replay(prof, recording, output, force=force, depth_topic=depth_topic, progress=update)
    if as_json:
        print_json(summary.to_dict())
        return
    console.print(session_table(summary, f"Replay with {prof.name}"))
    warning = arm_delay_warning(summary)
    if warning is not None:
        console.print(f"[yellow]note:[/yellow] {warning}")
    console.print(f"wrote {summary.output}")


@app.command("evaluate", cls=Command)
def evaluate_cmd(
    reference: Annotated[Path, typer.Argument(
        metavar="REFERENCE", help="Reference: CSV t,x,y,z, TUM text, or an MCAP / ROS bag with a PoseStamped reference.")],
    run: Annotated[Path, typer.Argument(
        metavar="RUN", help="The run MCAP (its /follow/tcp_pose), a CSV/TUM trajectory, or a bag.")],
    plot: Annotated[Path | None, typer.Option("--output", "-o", "--plot", metavar="IMAGE",
                                              help="Write reference vs robot per axis to this image.")] = None,
    ref_topic: Annotated[str | None, typer.Option("--ref-topic", metavar="TOPIC",
                                                  help="PoseStamped topic of an MCAP / bag reference.")] = None,
    run_topic: Annotated[str | None, typer.Option(
        "--run-topic", metavar="TOPIC", help="PoseStamped topic of the run (default /follow/tcp_pose).")] = None,
    max_lag: Annotated[float, typer.Option("--max-lag", metavar="SECONDS", help="Largest lag searched, s.")] = 1.0,
    associate: Annotated[Association, typer.Option(
        "--associate", metavar=choices(Association),
        help="interpolate: the run at every reference time (default); nearest: evo's nearest-time pairs within "
             "--max-diff (evo_ape's numbers).")] = Association.interpolate,
    max_diff: Annotated[float, typer.Option("--max-diff", metavar="SECONDS",
                                            help="nearest: largest time gap of a pair, s.")] = DEFAULT_MAX_DIFF_S,
    jump_threshold: Annotated[float, typer.Option(
        "--jump-threshold", metavar="MM",
        help="A target jump: a second difference of consecutive /follow/target points above this, mm.")] = 50.0,
    as_json: JsonOpt = False,
) -> None:
    """Per-axis accuracy (100 − MAPE, thesis Eq. 4.2), RMSE, p95/max error (mm) and lag (s); what a person sees: the
    arm's stillness where the reference rests (TCP path mm/s, peak-to-peak and std mm), the target's jumps, and its
    targets in the reference's no-hand frames (CSV rows of nan)."""
    from follow.sessions.evaluate import evaluate_run

    result = evaluate_run(reference, run, ref_topic=ref_topic, run_topic=run_topic, max_lag_s=max_lag,
                          association=associate.value, max_diff_s=max_diff, plot=plot,
                          jump_threshold_m=jump_threshold / 1000.0)
    if as_json:
        print_json(result.to_dict())
        return
    ev, smooth = result.evaluation, result.joints
    console.print(evaluation_table(ev, f"{run.name} vs {reference.name}"))
    console.print(person_table(ev))
    arm_parts = []
    if result.peak_tcp_speed_m_s is not None:
        arm_parts.append(f"measured peak TCP speed {result.peak_tcp_speed_m_s:.3f} m/s")
    if result.arm_delay_ms is not None:
        arm_parts.append(f"command → motion delay {result.arm_delay_ms:.1f} ms (what the run identified and "
                         "predicted the target over; the lag above is what remained)")
    if arm_parts:
        console.print("arm: " + "; ".join(arm_parts))
    if smooth is not None:
        console.print(f"joint commands: peak speed {smooth.peak_speed_rad_s:.2f} rad/s, peak acceleration "
                      f"{smooth.peak_accel_rad_s2:.2f} rad/s², p99 jerk {smooth.p99_jerk_rad_s3:.0f} rad/s³")
    for w in ev.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}")
    if result.plot is not None:
        console.print(f"wrote {result.plot}")


@app.command("demo", cls=Command)
def demo_cmd(
    out: Annotated[Path, typer.Option("--output", "-o", "--out", metavar="DIR",
                                      help="Directory for the runs and plots.")] = Path("out/demo"),
    recordings: Annotated[Path | None, typer.Option(
        "--recordings", metavar="DIR",
        help="Directory for the recording and its .ref.csv (default: the output directory).")] = None,
    scenario: Annotated[Scenario, typer.Option("--scenario", metavar=choices(Scenario),
                                               help="Synthetic scenario.")] = Scenario.thesis_xyz,
    as_json: JsonOpt = False,
) -> None:
    """Record a synthetic session, replay it on the simulated UR5 with servoJ's 35 ms delay (vg_sor, robust) and on
    the ideal arm (robust), evaluate, plot."""
    from follow.sessions.demo import run_demo

    with staged_progress(not as_json) as stage:
        result = run_demo(out, scenario=scenario.value, progress=stage, recordings_dir=recordings)
    if as_json:
        print_json({name: ev.to_dict() | {"peak_tcp_speed_m_s": result.peak_tcp_speed_m_s.get(name),
                                          "arm_delay_ms": result.runs[name].arm_delay_ms}
                    for name, ev in result.evaluations.items()})
        return
    console.print(f"recorded {result.recording.output} ({result.recording.frames} frames) and {result.recording.reference}")
    for name, run in result.runs.items():
        console.print(session_table(run, f"Replay with {name}"))
    for name, ev in result.evaluations.items():
        console.print(evaluation_table(ev, f"{scenario.value} replayed with {name}"))
    console.print(comparison_table(result.evaluations, result.peak_tcp_speed_m_s,
                                   {name: run.arm_delay_ms for name, run in result.runs.items()}))
    console.print(person_comparison_table(result.evaluations))
    for name, path in result.plots.items():
        console.print(f"plot ({name}): {path}")


@profiles_app.command("list", cls=Command)
def profiles_list(as_json: JsonOpt = False) -> None:
    """The profiles found (./profiles, $FOLLOW_PROFILE_PATH, shipped)."""
    from follow.profile import list_profiles, load_profile

    found = list_profiles()
    if as_json:
        print_json({n: str(p) for n, p in found.items()})
        return
    from rich.table import Table

    table = Table(title="Profiles")
    table.add_column("name")
    table.add_column("description")
    table.add_column("file")
    for name, path in found.items():
        try:
            desc = load_profile(str(path)).description
        except FollowError as exc:
            desc = f"[red]invalid: {exc.one_line()}[/red]"
        table.add_row(name, desc, str(path))
    console.print(table)


@profiles_app.command("show", cls=Command)
def profiles_show(name: Annotated[str, typer.Argument(metavar="NAME|FILE", help="Profile name or path.")],
                  overrides: SetOpt = None,
                  as_json: JsonOpt = False) -> None:
    """The fully resolved profile (extends and --set applied) as YAML."""
    prof = resolve_profile(name, overrides)
    if as_json:
        print_json(prof.to_dict())
    else:
        print(prof.to_yaml(), end="")


@profiles_app.command("check", cls=Command)
def profiles_check(path: Annotated[Path, typer.Argument(metavar="FILE", help="A profile YAML file.")],
                   overrides: SetOpt = None) -> None:
    """Validate a profile file strictly; exit 1 with the offending key when it is wrong."""
    prof = resolve_profile(str(path), overrides)
    console.print(f"{path}: valid profile {prof.name!r}")


# commands that live in their own modules, registered explicitly
for _module in (perception_cmds, live_cmds, import_cmds, scene_cmds):
    _module.register(app)
sweep_cmds.register(app)


def main() -> None:
    """Entry point: run the app; a FollowError becomes one line on stderr and exit code 1."""
    try:
        app()
    except FollowError as exc:
        if _state["debug"]:
            traceback.print_exc()
        err_console.print(f"[bold red]error:[/bold red] {escape(exc.one_line())}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)
    except Exception as exc:
        if _state["debug"]:
            traceback.print_exc()
        err_console.print(f"[bold red]internal error:[/bold red] {type(exc).__name__}: {escape(str(exc))} — "
                          "rerun with --debug for the traceback and report it", highlight=False, soft_wrap=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
