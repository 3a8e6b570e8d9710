"""`follow import SRC -o REC.mcap`: bags, MCAP, PCD and depth image sequences → a follow depth recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.options import Command, DepthEncoding, DepthFormat, DepthTopicOpt, ForceOpt, JsonOpt, choices
from cli.render import console, print_json, progress_bar


def import_cmd(
    src: Annotated[Path, typer.Argument(metavar="SOURCE", help="A ROS 1 .bag, ROS 2 bag, MCAP, PCD, depth image(s), a "
                                                               "folder of them, or a TUM depth.txt.")],
    output: Annotated[Path, typer.Option("--output", "-o", metavar="FILE",
                                         help="The depth recording (MCAP) to write.")],
    depth_topic: DepthTopicOpt = None,
    info_topic: Annotated[str | None, typer.Option("--info-topic", metavar="TOPIC", help="CameraInfo topic.")] = None,
    fx: Annotated[float | None, typer.Option("--fx", metavar="PX", help="Focal length x, pixels.")] = None,
    fy: Annotated[float | None, typer.Option("--fy", metavar="PX", help="Focal length y, pixels (default: fx).")] = None,
    cx: Annotated[float | None, typer.Option("--cx", metavar="PX", help="Principal point x, pixels.")] = None,
    cy: Annotated[float | None, typer.Option("--cy", metavar="PX", help="Principal point y, pixels.")] = None,
    intrinsics: Annotated[Path | None, typer.Option(
        "--intrinsics", metavar="FILE",
        help="Intrinsics file: JSON (fx fy cx cy | K, depth_unit_m) or PCL grabber XML.")] = None,
    depth_unit: Annotated[float | None, typer.Option(
        "--depth-unit", metavar="M", help="Metres per depth count (0.001 = mm; SR305: 0.000125).")] = None,
    rate: Annotated[float | None, typer.Option(
        "--rate", metavar="HZ",
        help="Frame rate of an image sequence, Hz (default: stamps from the list file or names, else 30).")] = None,
    depth_encoding: Annotated[DepthEncoding, typer.Option(
        "--depth-encoding", metavar=choices(DepthEncoding),
        help="Image files: plain counts, or sun (SUN RGB-D's bit-rotated PNGs).")] = DepthEncoding.plain,
    depth_format: Annotated[DepthFormat, typer.Option(
        "--depth-format", metavar=choices(DepthFormat),
        help="raw: sensor_msgs/Image; rvl: lossless compressedDepth (millimetres only, ≈0.6× the size).")
    ] = DepthFormat.raw,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Convert a recording from elsewhere into a follow depth recording that `follow replay` reads."""
    from follow.importers import ImportOptions, Intrinsics, import_source

    options = ImportOptions(depth_topic=depth_topic, info_topic=info_topic, intrinsics_file=intrinsics, rate_hz=rate,
                            intrinsics=Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, depth_unit_m=depth_unit),
                            depth_encoding=depth_encoding.value, depth_format=depth_format.value)
    with progress_bar("importing", not as_json) as update:
        summary = import_source(src, output, options, force=force, progress=update)
    if as_json:
        print_json(summary.to_dict())
        return
    chosen = ", ".join(f"{k} {v}" for k, v in summary.details.items() if v)
    console.print(f"wrote {summary.output} ({summary.frames} frames {summary.width}×{summary.height}, "
                  f"{summary.duration_s:.2f} s, {summary.skipped} skipped) from {summary.kind} {summary.source}",
                  highlight=False, soft_wrap=True)
    if chosen:
        console.print(f"  {chosen}", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add the `import` command to the app."""
    app.command("import", cls=Command)(import_cmd)
