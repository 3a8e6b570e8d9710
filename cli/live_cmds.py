"""`follow follow`: the live loop with a live status panel (registered by cli.main)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Group
from rich.panel import Panel
from rich.table import Table

from cli.grammar import CAMERA_METAVAR, ROBOT_METAVAR, camera_arg, parse_camera, parse_robot, robot_arg
from cli.options import FLAG, Command, ForceOpt, JsonOpt, ProfileOpt, ScenarioOpt, SetOpt, resolve_profile
from cli.render import arm_delay_warning, console, err_console, print_json, session_table
from follow.robots.ur_modes import RUNTIME_STATE_NAMES as RUNTIME_STATES
from follow.robots.ur_modes import SAFETY_MODE_NAMES as SAFETY_MODES

if TYPE_CHECKING:
    from follow.live.session import LiveStatus, LiveSummary


def _xyz(p: object) -> str:
    if p is None:
        return "—"
    x, y, z = (float(v) for v in p)  # type: ignore[attr-defined]
    return f"{x:+.3f} {y:+.3f} {z:+.3f}"


def status_panel(st: LiveStatus) -> Panel:
    """The live panel: camera, per-stage latency, target / goal / TCP, control timing, safety."""
    table = Table.grid(padding=(0, 2))
    table.add_column(style="bold")
    table.add_column()
    table.add_row("camera", f"{st.camera}  {st.camera_fps_hz:5.1f} fps  {st.frames} frames, {st.targets} targets, "
                            f"{st.dropped_frames} dropped")
    stages = "  ".join(f"{k} {v:.1f}" for k, v in st.stage_ms.items())
    table.add_row("latency ms", stages or "—")
    age = f"  (seen {st.target_age_s * 1e3:.0f} ms ago)" if st.target_age_s is not None else ""
    table.add_row("target (camera) m", _xyz(st.target_m) + age)
    table.add_row("goal (base) m", _xyz(st.goal_m))
    table.add_row("TCP (base) m", _xyz(st.tcp_m))
    table.add_row("control", f"{st.robot}  {st.control_hz:.0f} Hz  {st.cycles} cycles  period median "
                             f"{st.period_median_ms:.3f} ms, p99 {st.period_p99_ms:.3f} ms, {st.late_cycles} late")
    mode = SAFETY_MODES.get(st.safety_mode, str(st.safety_mode))
    state = RUNTIME_STATES.get(st.runtime_state, str(st.runtime_state))
    halted = "  [yellow]halted[/yellow]" if st.halted else ""
    last = f"  last event: {st.safety_last}" if st.safety_last else ""
    table.add_row("safety", f"{mode}, program {state}{halted}{last}")
    return Panel(table, title=f"follow — {st.elapsed_s:6.1f} s", subtitle="Ctrl-C stops the robot", expand=False)


@contextmanager
def live_panel(enabled: bool) -> Iterator[Callable[[LiveStatus], None] | None]:
    """A rich.live panel on stderr (a terminal only); yields the status callback (None when disabled)."""
    if not enabled or not err_console.is_terminal:
        yield None
        return
    from rich.live import Live

    with Live(console=err_console, auto_refresh=False, transient=True) as live:

        def update(st: LiveStatus) -> None:
            live.update(status_panel(st), refresh=True)

        yield update


def summary_view(s: LiveSummary, title: str) -> Group:
    """The session table plus the control loop's timing and how it ended."""
    stop = f"{s.stop_latency_ms:.2f} ms" if s.stop_latency_ms is not None else "n/a"
    lines = (f"camera: {s.camera_fps_hz:.1f} fps, {s.dropped_frames} frames dropped\n"
             f"control: {s.robot} at {s.control_hz:.0f} Hz, {s.cycles} cycles, period median "
             f"{s.period_median_ms:.3f} / p99 {s.period_p99_ms:.3f} / max {s.period_max_ms:.3f} ms, p99 jitter "
             f"{s.jitter_p99_ms:.3f} ms, {s.missed_cycles} missed, {s.late_cycles} late; stop sent after {stop}\n"
             f"ended: {s.stopped_by}")
    return Group(session_table(s, title), lines)


def finish(summary: LiveSummary, as_json: bool, title: str) -> None:
    """Render the summary; Ctrl-C exits 130 with one line (the robot is stopped by then)."""
    if as_json:
        print_json(summary.to_dict())
    else:
        console.print(summary_view(summary, title))
        warning = arm_delay_warning(summary)
        if warning is not None and not summary.error:
            console.print(f"[yellow]note:[/yellow] {warning}")
        if summary.output != Path(""):
            console.print(f"wrote {summary.output}")
    if summary.interrupted:
        where = f"; the run up to now is in {summary.output}" if summary.output != Path("") else ""
        err_console.print(f"interrupted: the robot was stopped and disconnected{where}", highlight=False,
                          soft_wrap=True)
        raise typer.Exit(130)


def follow_cmd(
    camera: Annotated[str, typer.Option("--camera", metavar=CAMERA_METAVAR, parser=camera_arg,
                                        help="The camera to follow with.")] = "synthetic",
    robot: Annotated[str, typer.Option("--robot", metavar=ROBOT_METAVAR, parser=robot_arg,
                                       help="sim: the real-time simulator; rtde://HOST: a real UR.")] = "sim",
    record: Annotated[Path | None, typer.Option("--output", "-o", "--record", metavar="FILE",
                                                help="Write the run (ROS 2 MCAP) here.")] = None,
    duration: Annotated[float | None, typer.Option("--duration", metavar="SECONDS",
                                                   help="Stop after this many seconds.")] = None,
    scenario: ScenarioOpt = None,
    move_to_start: Annotated[bool, typer.Option(
        "--move-to-start", metavar=FLAG,
        help="First move the arm to robot.q_start_deg (slow moveJ, checked against the envelope).")] = False,
    record_depth: Annotated[bool, typer.Option(
        "--record-depth/--no-record-depth", metavar=FLAG,
        help="With --output: keep the camera frames in the run too (replayable).")] = True,
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Follow the fingertip live: camera → perception → planner → robot at the robot's rate, with a live panel.

    Ctrl-C, the duration, target loss, the end of a recording, a robot fault or an error all end in a controlled stop (servoStop/stopJ) and a clean disconnect.
    """  # noqa: E501 - typer shows each docstring line as is
    from follow.live.session import run_live

    extra = [*parse_camera(camera), *parse_robot(robot)]
    if scenario is not None:
        extra.append(f"camera.scenario={scenario.value}")
    prof = resolve_profile(profile, overrides, extra)
    with live_panel(not as_json) as status:
        summary = run_live(prof, record, force=force, duration_s=duration, status=status, move_to_start=move_to_start,
                           record_depth=record_depth)
    finish(summary, as_json, f"Follow with {prof.name}")


def register(app: typer.Typer) -> None:
    """Add `follow follow` to the app."""
    app.command("follow", cls=Command)(follow_cmd)
