"""The `follow` command line: parse, build the config, call the library, render. No math, no devices here."""

from __future__ import annotations

import logging
import sys
import traceback
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from cli import import_cmds, live_cmds, perception_cmds, sweep_cmds
from cli.options import ForceOpt, JsonOpt, ProfileOpt, SetOpt, resolve_profile
from cli.render import (
    arm_delay_warning,
    comparison_table,
    console,
    err_console,
    evaluation_table,
    print_json,
    progress_bar,
    session_table,
    staged_progress,
)
from follow import __version__
from follow.errors import ConfigError, FollowError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Make a UR arm follow a fingertip seen by a depth camera; record, replay, evaluate.")
profiles_app = typer.Typer(no_args_is_help=True, help="List, show and check profiles.")
app.add_typer(profiles_app, name="profiles")

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        print(f"follow {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks and debug logs.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show info logs.")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
) -> None:
    _state["debug"] = debug
    level = logging.DEBUG if debug else logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


@app.command("record")
def record_cmd(
    output: Annotated[Path, typer.Option("--output", "-o", help="The MCAP file to write.")],
    camera: Annotated[str, typer.Option("--camera", help="synthetic | kinect2 | realsense")] = "synthetic",
    scenario: Annotated[str | None, typer.Option("--scenario", help="thesis-xyz, lissajous, steps, still.")] = None,
    duration: Annotated[float | None, typer.Option("--duration", help="Seconds to record (scenario default).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Synthetic noise seed.")] = None,
    depth_format: Annotated[str | None, typer.Option(
        "--depth-format", help="raw: sensor_msgs/Image (default); rvl: lossless compressedDepth, ≈40 % smaller files.")] = None,
    color: Annotated[str | None, typer.Option(
        "--color", help="kinect2: also record the registered colour, raw (bgra8 Image) or jpeg (CompressedImage).")] = None,
    reference_robot: Annotated[str | None, typer.Option(
        "--reference-robot", help="rtde://HOST: log that robot's TCP pose (RTDE) into the recording as the reference.")] = None,
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Record a camera session to ROS 2 MCAP (+ OUT.ref.csv, the reference TCP path, for synthetic cameras)."""
    from contextlib import nullcontext

    from follow.sessions.record import record
    from follow.sessions.reference_robot import open_reference_robot

    extra = [f"camera.type={camera}"]
    if scenario is not None:
        extra.append(f"camera.scenario={scenario}")
    if duration is not None:
        extra.append(f"camera.duration_s={duration}")
    if seed is not None:
        extra.append(f"camera.seed={seed}")
    if depth_format is not None:
        extra.append(f"camera.depth_format={depth_format}")
    if color is not None:
        extra += ["camera.registered_color=true", f"camera.color_format={color}"]
    if reference_robot is not None:
        extra.append("camera.realtime=true")  # the robot moves in real time: so must the camera
    prof = resolve_profile(profile, overrides, extra)
    with (open_reference_robot(reference_robot, prof.robot) if reference_robot else nullcontext()) as ref, \
            progress_bar("recording", not as_json) as update:
        summary = record(prof, output, force=force, progress=update, hook=ref)
    if as_json:
        print_json(summary.to_dict() | ({"reference_poses": ref.written} if ref is not None else {}))
        return
    console.print(f"wrote {summary.output} ({summary.frames} frames, {summary.duration_s:.1f} s, "
                  f"{summary.bytes_written / max(summary.frames, 1) / 1024:.0f} KiB/frame, "
                  f"{summary.dropped_frames} dropped)")
    if summary.reference:
        console.print(f"wrote {summary.reference} (reference TCP trajectory)")
    if ref is not None:
        console.print(f"logged {ref.written} TCP poses of {reference_robot} (the reference)")


@app.command("replay")
def replay_cmd(
    recording: Annotated[Path, typer.Argument(help="A depth recording: ROS 2 MCAP, ROS 1 .bag or ROS 2 bag.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="The run MCAP to write.")],
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    rate: Annotated[float | None, typer.Option("--rate", help="0: as fast as possible (default); 1.0: real time.")] = None,
    depth_topic: Annotated[str | None, typer.Option("--depth-topic", help="Depth Image topic (when several).")] = None,
    robot: Annotated[str, typer.Option(
        "--robot", help="sim: simulated time (default); rtde://HOST: the live loop on a real UR, in real time.")] = "sim",
    move_to_start: Annotated[bool, typer.Option(
        "--move-to-start", help="With --robot rtde://: first move the arm to robot.q_start_deg (slow moveJ).")] = False,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Send every frame through perception → mapping → planner → simulated UR5; write a run MCAP."""
    from follow.sessions.engine import replay

    extra = [f"run.rate={rate}"] if rate is not None else []
    if robot != "sim":
        from cli.live_cmds import finish, live_panel
        from follow.live.session import parse_robot, replay_live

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


@app.command("evaluate")
def evaluate_cmd(
    reference: Annotated[Path, typer.Argument(
        help="Reference: CSV t,x,y,z, TUM text, or an MCAP / ROS bag with a PoseStamped reference.")],
    run: Annotated[Path, typer.Argument(help="The run MCAP (its /follow/tcp_pose), a CSV/TUM trajectory, or a bag.")],
    plot: Annotated[Path | None, typer.Option("--plot", help="Write reference vs robot per axis to this image.")] = None,
    ref_topic: Annotated[str | None, typer.Option("--ref-topic", help="PoseStamped topic of an MCAP / bag reference.")] = None,
    run_topic: Annotated[str | None, typer.Option(
        "--run-topic", help="PoseStamped topic of the run (default /follow/tcp_pose).")] = None,
    max_lag: Annotated[float, typer.Option("--max-lag", help="Largest lag searched, s.")] = 1.0,
    associate: Annotated[str, typer.Option(
        "--associate", help="interpolate: the run at every reference time (default); nearest: evo's nearest-time "
                            "pairs within --max-diff (evo_ape's numbers).")] = "interpolate",
    max_diff: Annotated[float, typer.Option("--max-diff", help="nearest: largest time gap of a pair, s.")] = 0.01,
    as_json: JsonOpt = False,
) -> None:
    """Per-axis accuracy (100 − MAPE, thesis Eq. 4.2), RMSE, p95/max error (mm) and lag (s)."""
    from follow.evaluate import ASSOCIATIONS, evaluate, joint_smoothness
    from follow.formats.trajectories import (
        RUN_TCP_TOPIC,
        load_arm_delay_ms,
        load_joint_commands,
        load_trajectory,
        run_peak_tcp_speed_m_s,
    )

    ref = load_trajectory(reference, ref_topic)
    robot = load_trajectory(run, run_topic or RUN_TCP_TOPIC)
    if associate not in ASSOCIATIONS:
        raise ConfigError(f"--associate {associate!r} is unknown", f"use one of {', '.join(ASSOCIATIONS)}")
    if not max_diff > 0:
        raise ConfigError(f"--max-diff {max_diff} must be positive", "give the largest time gap in seconds, e.g. 0.01")
    ev = evaluate(ref, robot, max_lag_s=max_lag, association=associate, max_diff_s=max_diff)
    commands = load_joint_commands(run)
    smooth = joint_smoothness(*commands) if commands is not None else None
    arm = {"arm_delay_ms": load_arm_delay_ms(run), "peak_tcp_speed_m_s": run_peak_tcp_speed_m_s(run, robot)}
    if plot is not None:
        from follow.sessions.plots import plot_axes

        plot_axes(ref, robot, ev, plot, title=run.name)
    if as_json:
        print_json(ev.to_dict() | arm | ({"plot": str(plot)} if plot else {})
                   | ({"joints": smooth.to_dict()} if smooth else {}))
        return
    console.print(evaluation_table(ev, f"{run.name} vs {reference.name}"))
    arm_parts = []
    if arm["peak_tcp_speed_m_s"] is not None:
        arm_parts.append(f"measured peak TCP speed {arm['peak_tcp_speed_m_s']:.3f} m/s")
    if arm["arm_delay_ms"] is not None:
        arm_parts.append(f"command → motion delay {arm['arm_delay_ms']:.1f} ms (what the run identified and predicted "
                         "the target over; the lag above is what remained)")
    if arm_parts:
        console.print("arm: " + "; ".join(arm_parts))
    if smooth is not None:
        console.print(f"joint commands: peak speed {smooth.peak_speed_rad_s:.2f} rad/s, peak acceleration "
                      f"{smooth.peak_accel_rad_s2:.2f} rad/s², p99 jerk {smooth.p99_jerk_rad_s3:.0f} rad/s³")
    for w in ev.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {escape(w)}")
    if plot is not None:
        console.print(f"wrote {plot}")


@app.command("demo")
def demo_cmd(
    out: Annotated[Path, typer.Option("--out", help="Directory for the recording, runs and plots.")] = Path("out/demo"),
    scenario: Annotated[str, typer.Option("--scenario", help="Synthetic scenario.")] = "thesis-xyz",
    as_json: JsonOpt = False,
) -> None:
    """Record a synthetic session, replay it on the simulated UR5 with servoJ's 35 ms delay (vg_sor, robust) and on
    the ideal arm (robust), evaluate, plot."""
    from follow.sessions.demo import run_demo

    with staged_progress(not as_json) as stage:
        result = run_demo(out, scenario=scenario, progress=stage)
    if as_json:
        print_json({name: ev.to_dict() | {"peak_tcp_speed_m_s": result.peak_tcp_speed_m_s.get(name),
                                          "arm_delay_ms": result.runs[name].arm_delay_ms}
                    for name, ev in result.evaluations.items()})
        return
    console.print(f"recorded {result.recording.output} ({result.recording.frames} frames) and {result.recording.reference}")
    for name, run in result.runs.items():
        console.print(session_table(run, f"Replay with {name}"))
    for name, ev in result.evaluations.items():
        console.print(evaluation_table(ev, f"{scenario} replayed with {name}"))
    console.print(comparison_table(result.evaluations, result.peak_tcp_speed_m_s,
                                   {name: run.arm_delay_ms for name, run in result.runs.items()}))
    for name, path in result.plots.items():
        console.print(f"plot ({name}): {path}")


@profiles_app.command("list")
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


@profiles_app.command("show")
def profiles_show(name: Annotated[str, typer.Argument(help="Profile name or path.")], overrides: SetOpt = None,
                  as_json: JsonOpt = False) -> None:
    """The fully resolved profile (extends and --set applied) as YAML."""
    prof = resolve_profile(name, overrides)
    if as_json:
        print_json(prof.to_dict())
    else:
        print(prof.to_yaml(), end="")


@profiles_app.command("check")
def profiles_check(path: Annotated[Path, typer.Argument(help="A profile YAML file.")], overrides: SetOpt = None) -> None:
    """Validate a profile file strictly; exit 1 with the offending key when it is wrong."""
    prof = resolve_profile(str(path), overrides)
    console.print(f"{path}: valid profile {prof.name!r}")


# commands that live in their own modules, registered explicitly
for _module in (perception_cmds, live_cmds, import_cmds):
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
