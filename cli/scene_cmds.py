"""`follow export`: a run (or a foreign MCAP with UR joint states) with the 3-D scene topics added."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.options import FLAG, Command, ForceOpt, JsonOpt
from cli.render import console, print_json


def export_cmd(
    run: Annotated[Path, typer.Argument(metavar="RUN", help="A run MCAP, or any MCAP with UR joint states.")],
    output: Annotated[Path, typer.Option("--output", "-o", metavar="FILE",
                                         help="The MCAP to write: every message of RUN plus the scene.")],
    depth_recording: Annotated[Path | None, typer.Option(
        "--depth-recording", metavar="FILE",
        help="The recording whose depth gives the point cloud (default: RUN's own depth, if any).")] = None,
    copy_depth: Annotated[bool, typer.Option(
        "--copy-depth", metavar=FLAG, help="Also copy that recording's depth frames (for Foxglove's Image panel).")] = False,
    model: Annotated[str | None, typer.Option(
        "--model", metavar="UR5|UR10e|…", help="The arm, over the profile stored in RUN (default UR5).")] = None,
    joint_rate_hz: Annotated[float, typer.Option(
        "--tf-rate", metavar="HZ", help="At most this many /tf a second (0: one per joint state).")] = 50.0,
    cloud_rate_hz: Annotated[float, typer.Option("--cloud-rate", metavar="HZ", help="Point clouds a second.")] = 10.0,
    cloud_stride: Annotated[int, typer.Option("--cloud-stride", metavar="PIXELS",
                                              help="Take every n-th pixel of each row and column.")] = 4,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Add the 3-D scene (URDF on /robot_description, /tf_static and /tf per joint state, the camera, a decimated
    point cloud, target and goal spheres) to RUN, for Foxglove, rviz2 and Rerun (docs/scene.md)."""
    from follow.sessions.export import export_scene

    s = export_scene(run, output, force=force, model=model, depth_recording=depth_recording, copy_depth=copy_depth,
                     joint_rate_hz=joint_rate_hz, cloud_rate_hz=cloud_rate_hz, cloud_stride=cloud_stride)
    if as_json:
        print_json(s.to_dict())
        return
    topics = ", ".join(f"{t} ({n})" for t, n in s.scene_messages.items())
    console.print(f"wrote {s.output}: {s.copied_messages:,} messages copied, scene of {s.model} added: {topics}",
                  highlight=False)


def register(app: typer.Typer) -> None:
    """Add the `export` command to the app."""
    app.command("export", cls=Command)(export_cmd)
