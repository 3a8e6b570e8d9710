"""`follow filter` and `follow view`: one frame or cloud through a profile's perception chain, for people and scripts."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.table import Table

from cli.grammar import stage_overrides
from cli.options import (
    FLAG,
    Backend,
    Command,
    DepthTopicOpt,
    ForceOpt,
    JsonOpt,
    NearestMethod,
    PcdFormat,
    ProfileOpt,
    SetOpt,
    choices,
    enum_value,
    resolve_profile,
)
from cli.render import console, err_console, print_json

if TYPE_CHECKING:
    from follow.importers.intrinsics import Intrinsics
    from follow.sessions.inspect import FilterSummary

InputArg = Annotated[Path, typer.Argument(
    metavar="SOURCE", help="A .pcd cloud, a depth image (.png .tif .tiff .pgm .npy), a folder or list of them, or a "
                           "recording: MCAP, ROS 1 .bag or ROS 2 bag.")]
FrameOpt = Annotated[int | None, typer.Option("--frame", metavar="N", min=0,
                                              help="Frame of a recording or image sequence (from 0; default 0).")]
FxOpt = Annotated[float | None, typer.Option("--fx", metavar="PX", help="Depth image: focal length x, pixels.")]
FyOpt = Annotated[float | None, typer.Option("--fy", metavar="PX",
                                             help="Depth image: focal length y, pixels (default: fx).")]
CxOpt = Annotated[float | None, typer.Option("--cx", metavar="PX", help="Depth image: principal point x, pixels.")]
CyOpt = Annotated[float | None, typer.Option("--cy", metavar="PX", help="Depth image: principal point y, pixels.")]
IntrinsicsOpt = Annotated[Path | None, typer.Option(
    "--intrinsics", metavar="FILE", help="Depth image: intrinsics file, JSON (fx fy cx cy | K, depth_unit_m) or PCL "
                                         "grabber XML (--fx … override it).")]
UnitOpt = Annotated[float | None, typer.Option("--depth-unit", metavar="M", help="Depth image: metres per count "
                                               "(default 0.001 for 16-bit, 1.0 for float; SR305: 0.000125).")]
VoxelOpt = Annotated[str | None, typer.Option("--voxel", metavar="LEAF|off", help="VoxelGrid leaf, m (e.g. 0.01).")]
SorOpt = Annotated[str | None, typer.Option("--sor", metavar="K,STD|off",
                                            help="StatisticalOutlierRemoval K,STD (e.g. 25,1.0).")]
RorOpt = Annotated[str | None, typer.Option("--ror", metavar="RADIUS,MIN|off",
                                            help="RadiusOutlierRemoval RADIUS,MIN (e.g. 0.02,14).")]
CropOpt = Annotated[str | None, typer.Option("--crop", metavar="MIN,MAX|off", help="Depth crop MIN,MAX, m "
                                                                                   "(e.g. 0.5,1.85).")]
BackendOpt = Annotated[Backend | None, typer.Option("--backend", metavar=choices(Backend),
                                                    help="exact (PCL rules) or fast (organized image).")]
NearestOpt = Annotated[NearestMethod | None, typer.Option("--nearest", metavar=choices(NearestMethod),
                                                          help="raw (nearest point) or robust (supported).")]
FilterProfileOpt = Annotated[str | None, typer.Option(
    "--profile", "-p", metavar="NAME|FILE",
    help="Profile name (see `follow profiles list`) or YAML path; default robust. Without it, --voxel/--sor/--ror/--crop "
         "run only those filters on the whole cloud, as PCL's tools do.")]
DEFAULT_PROFILE = "robust"


def _intrinsics(fx: float | None, fy: float | None, cx: float | None, cy: float | None, depth_unit: float | None,
                file: Path | None) -> Intrinsics:
    from follow.importers.intrinsics import Intrinsics, load_intrinsics

    given = Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, depth_unit_m=depth_unit)
    return load_intrinsics(file).overridden_by(given) if file is not None else given


def _point(p: np.ndarray | None) -> str:
    if p is None:
        return "—"
    return f"({p[0]:+.4f}, {p[1]:+.4f}, {p[2]:+.4f}) m, range {float(np.linalg.norm(p)):.4f} m"


def filter_table(s: FilterSummary) -> Table:
    """Points and compute time after each stage, like PCL's command-line tools report them, and what each stage ran
    with (a crop that did not run shows as ``off``, and says why when PCL-style flags turned it off)."""
    table = Table()
    for col in ("stage", "points", "ms"):
        table.add_column(col, justify="right")
    table.add_column("settings", justify="left")
    # the "cloud" time (depth → points, NaNs dropped) belongs to the "valid" count
    timed = {("valid" if k == "cloud" else k): v for k, v in s.stage_ms.items()}
    for name, n in s.stage_points.items():
        ms = timed.get(name)
        table.add_row(name, f"{n:,}", f"{ms:.3f}" if ms is not None else "", s.settings.get(name, ""))
        if name == "valid" and "crop" not in s.stage_points and "crop" in s.settings:
            table.add_row("crop", "", "", s.settings["crop"])
    for name in (k for k in timed if k not in s.stage_points):
        table.add_row(name, "", f"{timed[name]:.3f}", s.settings.get(name, ""))
    table.add_row("[bold]total[/bold]", "", f"[bold]{s.total_ms:.3f}[/bold]")
    return table


def filter_cmd(
    source: InputArg,
    output: Annotated[Path | None, typer.Option("--output", "-o", metavar="FILE",
                                                help="The filtered cloud (PCD) to write.")] = None,
    profile: FilterProfileOpt = None,
    overrides: SetOpt = None,
    voxel: VoxelOpt = None,
    sor: SorOpt = None,
    ror: RorOpt = None,
    crop: CropOpt = None,
    backend: BackendOpt = None,
    nearest: NearestOpt = None,
    frame: FrameOpt = None,
    depth_topic: DepthTopicOpt = None,
    fx: FxOpt = None,
    fy: FyOpt = None,
    cx: CxOpt = None,
    cy: CyOpt = None,
    depth_unit: UnitOpt = None,
    intrinsics: IntrinsicsOpt = None,
    data_format: Annotated[PcdFormat, typer.Option("--format", metavar=choices(PcdFormat), help="PCD data format.")]
    = PcdFormat.binary,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Run a profile's filter chain on one cloud or frame; write the filtered cloud; print points per stage.

    With --voxel/--sor/--ror/--crop and no --profile only those filters run, on the whole cloud (the exact backend),
    as PCL's pcl_voxel_grid / pcl_outlier_removal do; with --profile they change that profile's stages.
    """
    from follow.sessions.inspect import filter_input, filter_overrides

    stages = stage_overrides(voxel=voxel, sor=sor, ror=ror, crop=crop, backend=enum_value(backend),
                             nearest=enum_value(nearest))
    extra, pcl_style = filter_overrides(stages, profile_given=profile is not None,
                                        stage_given=any(v is not None for v in (voxel, sor, ror, crop)))
    prof = resolve_profile(profile or DEFAULT_PROFILE, [*extra, *(overrides or [])])
    s = filter_input(prof, source, output, frame_index=frame, depth_topic=depth_topic,
                     intrinsics=_intrinsics(fx, fy, cx, cy, depth_unit, intrinsics), data_format=data_format.value,
                     force=force, pcl_style=pcl_style)
    if as_json:
        print_json(s.to_dict())
        return
    frame_text = f" frame {s.frame_index}" if s.frame_index is not None else ""
    through = "PCL-style flags" if s.pcl_style else f"profile {s.profile}"
    console.print(f"{s.source}{frame_text} through {through} ({s.backend} backend)", highlight=False)
    console.print(filter_table(s))
    console.print(f"raw nearest point: {_point(s.raw_nearest_m)}", highlight=False)
    if s.target_m is not None:
        console.print(f"target: {_point(s.target_m)}, confidence {s.confidence:.2f}", highlight=False)
    else:
        console.print(f"target: none ({s.reason})", highlight=False)
    if s.target_error_mm is not None:
        raw = f", raw nearest {s.raw_error_mm:.1f} mm" if s.raw_error_mm is not None else ""
        console.print(f"error vs ground truth: {s.target_error_mm:.2f} mm{raw}", highlight=False)
    for note in s.notes:
        err_console.print(f"[yellow]note:[/yellow] {note}")
    if s.output is not None:
        console.print(f"wrote {s.output} ({s.points_written:,} points)", highlight=False)


def view_cmd(
    source: InputArg,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", metavar="IMAGE|RRD", help="The image to write (PNG); with --3d the .rrd to save.")] = None,
    three_d: Annotated[bool, typer.Option(
        "--3d", metavar=FLAG, help="Show a run in Rerun: the arm, point cloud, target, goal and TCP trail over time "
        "(needs pip install 'follow[rerun]'); with -o FILE.rrd save it instead.")] = False,
    profile: ProfileOpt = "robust",
    overrides: SetOpt = None,
    voxel: VoxelOpt = None,
    sor: SorOpt = None,
    ror: RorOpt = None,
    crop: CropOpt = None,
    backend: BackendOpt = None,
    nearest: NearestOpt = None,
    frame: FrameOpt = None,
    depth_topic: DepthTopicOpt = None,
    fx: FxOpt = None,
    fy: FyOpt = None,
    cx: CxOpt = None,
    cy: CyOpt = None,
    depth_unit: UnitOpt = None,
    intrinsics: IntrinsicsOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Draw one depth frame with the raw nearest pixel and the profile's chosen target marked; with --3d show a run
    as a 3-D scene in Rerun."""
    if three_d:
        from follow.sessions.view3d import view_3d

        saved = view_3d(source, rrd_path=output, spawn=output is None)
        if as_json:
            print_json({"rrd": str(saved) if saved else None})
        elif saved is not None:
            console.print(f"wrote {saved} (open it with: rerun {saved})", highlight=False)
        return
    if output is None:
        raise typer.BadParameter("give the image to write with -o/--output (or --3d to view a run in Rerun)")
    from follow.sessions.inspect import view_input

    extra = stage_overrides(voxel=voxel, sor=sor, ror=ror, crop=crop, backend=enum_value(backend),
                            nearest=enum_value(nearest))
    prof = resolve_profile(profile, [*extra, *(overrides or [])])
    s = view_input(prof, source, output, frame_index=frame, depth_topic=depth_topic,
                   intrinsics=_intrinsics(fx, fy, cx, cy, depth_unit, intrinsics), force=force)
    if as_json:
        print_json(s.to_dict())
        return
    raw = f"pixel ({s.raw_nearest_px[0]:.0f}, {s.raw_nearest_px[1]:.0f})" if s.raw_nearest_px else "none"
    target = (f"pixel ({s.target_px[0]:.0f}, {s.target_px[1]:.0f}), confidence {s.confidence:.2f}"
              if s.target_px else f"none ({s.reason})")
    console.print(f"raw nearest: {raw}; target: {target}", highlight=False)
    console.print(f"wrote {s.output}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add the `filter` and `view` commands to the app."""
    app.command("filter", cls=Command)(filter_cmd)
    app.command("view", cls=Command)(view_cmd)
