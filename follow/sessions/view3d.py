"""``follow view --3d``: a run in Rerun — the arm (its URDF, moved by the logged joints), the point cloud, the
target, the goal and the TCP's trail over time.

Rerun is an optional extra (``pip install 'follow[rerun]'``, rerun-sdk 0.41): its API changes between minor
versions, so the extra pins one. What is logged (entity paths; every spatial entity in a named transform frame of
the URDF's tree, the view shows them in ``base``, the controller's base frame):

- ``robot/…``: the URDF of :mod:`follow.formats.urdf` through rerun's URDF loader (geometry and fixed joints);
  for the UR3/5/10 with the ``follow[meshes]`` extra, without its primitives: ``robot_meshes/<link>`` then holds
  UR's mesh of each link (:mod:`follow.formats.meshes`) as a ``Mesh3D`` in the link's frame;
- ``transforms/joints/<joint>``: each revolute joint's ``T_origin · Rz(q)`` over time;
- ``transforms/camera/<i>``: the camera frame (extrinsic or the relative mapping's virtual camera,
  :mod:`follow.formats.scene`), static;
- ``world/cloud`` (camera frame), ``world/target`` (camera frame), ``world/goal`` (``base``),
  ``world/tcp`` and ``world/tcp_trail`` (``base``: the flange and its last ``trail_s`` seconds).

Time is the ``time`` timeline in integer nanoseconds (a duration for a run's clock, a timestamp for epoch stamps).
"""

from __future__ import annotations

import tempfile
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Message

from follow.errors import ConfigError
from follow.formats import meshes, scene, urdf
from follow.frames import FloatArray, depth_to_points
from follow.geometry import matrix_to_quat
from follow.kinematics import URModel
from follow.profile import Profile
from follow.sessions.export import DepthClouds, SceneEvent, iter_records, scene_inputs

APPLICATION_ID = "follow"
INSTALL_HINT = "pip install 'follow[rerun]'"
EPOCH_NS = 10**17  # stamps beyond this (after 1973) are wall-clock time: a timestamp timeline, else a duration

ENTITY_ROBOT = "robot"
ENTITY_MESHES = "robot_meshes"
MESH_RGB = (200, 204, 209)  # UR's light grey
ENTITY_CLOUD = "world/cloud"
ENTITY_TARGET = "world/target"
ENTITY_GOAL = "world/goal"
ENTITY_TCP = "world/tcp"
ENTITY_TRAIL = "world/tcp_trail"
ENTITY_JOINTS = "transforms/joints"
ENTITY_CAMERA = "transforms/camera"


def import_rerun() -> Any:
    """The ``rerun`` module; ConfigError (one line naming the install) when rerun-sdk is missing."""
    try:
        import rerun
    except ImportError:
        raise ConfigError("the 3-D view needs rerun-sdk, which is not installed", INSTALL_HINT) from None
    return rerun


def _time_column(rr: Any, ns: list[int], epoch: bool) -> Any:
    values = np.asarray(ns, dtype=np.int64)
    if epoch:
        return rr.TimeColumn("time", timestamp=values.astype("datetime64[ns]"))
    return rr.TimeColumn("time", duration=values.astype("timedelta64[ns]"))


def _set_time(rec: Any, ns: int, epoch: bool) -> None:
    if epoch:
        rec.set_time("time", timestamp=np.datetime64(ns, "ns"))
    else:
        rec.set_time("time", duration=np.timedelta64(ns, "ns"))


def view_3d(run_mcap: str | Path, rrd_path: str | Path | None = None, spawn: bool = True, *,
            profile: Profile | None = None, model: str | URModel | None = None, joint_topic: str | None = None,
            depth_recording: str | Path | None = None, joint_rate_hz: float = 50.0, cloud_rate_hz: float = 10.0,
            cloud_stride: int = 4, trail_s: float = 3.0, point_radius_m: float = 0.015) -> Path | None:
    """Show ``run_mcap`` in Rerun (module docstring), or save it as an ``.rrd``.

    Args:
        run_mcap: a run, an exported run, or any MCAP with UR joint states (as :func:`follow.sessions.export.export_scene`
            takes).
        rrd_path: save the recording to this ``.rrd`` instead of spawning a viewer (open it with ``rerun FILE``).
        spawn: without ``rrd_path``, start a Rerun viewer and stream to it.
        profile, model, joint_topic, depth_recording: as :func:`~follow.sessions.export.export_scene`.
        joint_rate_hz: joint transforms logged at most this often (Hz; 0: every joint state).
        cloud_rate_hz, cloud_stride: the cloud's rate (Hz) and pixel stride.
        trail_s: how many seconds of TCP path the trail shows.
        point_radius_m: the target and goal points' radius, m.

    Returns:
        The ``.rrd`` path when one was written, else None.

    Raises:
        ConfigError: rerun-sdk is not installed (one line: ``pip install 'follow[rerun]'``), or nothing to show to.
        RecordingError: the input cannot be read or has no UR joint states.
    """
    rr = import_rerun()
    import rerun.blueprint as rrb

    if rrd_path is None and not spawn:
        raise ConfigError("the 3-D view has nowhere to go", "give an .rrd path to save, or let it spawn a viewer")
    inputs = scene_inputs(run_mcap, profile=profile, model=model, joint_topic=joint_topic)
    arm = inputs.model
    epoch = inputs.start_ns > EPOCH_NS
    clouds = DepthClouds(Path(depth_recording) if depth_recording is not None else None, inputs)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())  # a fresh recording each call
    blueprint = rrb.Blueprint(rrb.Spatial3DView(
        origin="/", name=f"{Path(run_mcap).name}: {arm.name}",
        spatial_information=rrb.archetypes.SpatialInformation(target_frame=scene.BASE_FRAME,
                                                               axes=rr.ViewCoordinates.RIGHT_HAND_Z_UP)),
        collapse_panels=False)
    out: Path | None = None
    if rrd_path is not None:
        out = Path(rrd_path)
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.save(out, default_blueprint=blueprint)
    else:
        rec.spawn(default_blueprint=blueprint)

    link_meshes = meshes.link_meshes(arm)
    with tempfile.TemporaryDirectory(prefix="follow-urdf-") as tmp:
        urdf_file = Path(tmp) / f"{arm.name.lower()}.urdf"
        urdf_file.write_text(urdf.urdf_xml(arm, primitives=not link_meshes), encoding="utf-8")
        rr.urdf.UrdfTree.from_file_path(urdf_file, entity_path_prefix=ENTITY_ROBOT).log_urdf_to_recording(rec)
    for mesh in link_meshes:
        _log_mesh(rr, rec, mesh)

    placement = scene.extrinsic_placement(inputs.profile.mapping, inputs.camera_frame)
    if placement is None and inputs.first_target_cam_m is not None:
        placement = scene.virtual_placement(inputs.profile.mapping, inputs.camera_frame, arm.fk(inputs.q_start_rad),
                                            inputs.first_target_cam_m)
    if placement is not None:
        for i, (parent, child, T) in enumerate(placement.transforms):
            rec.log(f"{ENTITY_CAMERA}/{i}", rr.Transform3D(translation=T[:3, 3], quaternion=matrix_to_quat(T[:3, :3]),
                                                           parent_frame=parent, child_frame=child), static=True)
    for entity, frame in ((ENTITY_CLOUD, inputs.camera_frame), (ENTITY_TARGET, inputs.camera_frame),
                          (ENTITY_GOAL, scene.BASE_FRAME), (ENTITY_TCP, scene.BASE_FRAME),
                          (ENTITY_TRAIL, scene.BASE_FRAME)):
        rec.log(entity, rr.CoordinateFrame(frame), static=True)

    joint_ns: list[int] = []
    joint_q: list[FloatArray] = []
    tcp: list[FloatArray] = []
    joint_period = round(1e9 / joint_rate_hz) if joint_rate_hz > 0 else 0
    cloud_period = round(1e9 / cloud_rate_hz) if cloud_rate_hz > 0 else 0
    last_cloud: int | None = None
    stride = max(1, int(cloud_stride))

    def log_clouds(until_ns: int) -> None:
        nonlocal last_cloud
        for frame in clouds.until(until_ns):
            ns = scene.stamp_ns(frame.stamp_s)
            if not scene.due(last_cloud, ns, cloud_period):
                continue
            last_cloud = ns
            pts = depth_to_points(frame.depth_m(), frame.info)[::stride, ::stride].reshape(-1, 3)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            _set_time(rec, ns, epoch)
            rec.log(ENTITY_CLOUD, rr.Points3D(pts, radii=0.002, colors=[120, 160, 200]))

    def on_event(event: SceneEvent) -> None:
        if event.kind == "joints":
            if joint_ns and not scene.due(joint_ns[-1], event.ns, joint_period):
                return
            joint_ns.append(event.ns)
            joint_q.append(event.value)
            tcp.append(arm.fk(event.value)[:3, 3])
            return
        _set_time(rec, event.ns, epoch)
        if event.kind == "target":
            rec.log(ENTITY_TARGET, rr.Points3D([event.value], radii=point_radius_m, colors=[255, 115, 13]))
        elif event.kind == "goal":
            rec.log(ENTITY_GOAL, rr.Points3D([event.value], radii=point_radius_m, colors=[26, 204, 77]))

    for record, _, event in iter_records(inputs):
        if isinstance(record, Message):
            log_clouds(record.log_time)
        if event is not None:
            on_event(event)
    if joint_ns:
        log_clouds(joint_ns[-1])
        _log_joints(rr, rec, arm, joint_ns, joint_q, epoch)
        _log_tcp(rr, rec, joint_ns, tcp, epoch, trail_s)
    rec.flush()
    if out is not None:
        rec.disconnect()
    return out


def _log_mesh(rr: Any, rec: Any, mesh: meshes.LinkMesh) -> None:
    """One link's mesh, static, in the link's frame (with vertex normals, for shading)."""
    vertices = mesh.vertices_in_link()
    normals = meshes.vertex_normals(vertices, mesh.triangles)
    entity = f"{ENTITY_MESHES}/{mesh.link}"
    rec.log(entity, rr.CoordinateFrame(mesh.link), static=True)
    rec.log(entity, rr.Mesh3D(vertex_positions=vertices, triangle_indices=mesh.triangles, vertex_normals=normals,
                              albedo_factor=MESH_RGB), static=True)


def _log_joints(rr: Any, rec: Any, arm: URModel, joint_ns: list[int], joint_q: list[FloatArray], epoch: bool) -> None:
    """Each revolute joint's transform over time, one column send per joint."""
    q = np.asarray(joint_q, dtype=np.float64).reshape(-1, 6)
    n = q.shape[0]
    times = _time_column(rr, joint_ns, epoch)
    for i, joint in enumerate(urdf.revolute_joints(arm)):
        origin = matrix_to_quat(joint.origin()[:3, :3])
        half = 0.5 * q[:, i]
        turn = np.stack([np.zeros(n), np.zeros(n), np.sin(half), np.cos(half)], axis=1)
        quats = np.array([scene.quat_mul(origin, tuple(t)) for t in turn])
        columns = rr.Transform3D.columns(translation=np.tile(np.asarray(joint.xyz_m), (n, 1)), quaternion=quats,
                                         parent_frame=[joint.parent] * n, child_frame=[joint.child] * n)
        rec.send_columns(f"{ENTITY_JOINTS}/{joint.name}", indexes=[times], columns=columns)


def _log_tcp(rr: Any, rec: Any, joint_ns: list[int], tcp: list[FloatArray], epoch: bool, trail_s: float) -> None:
    """The flange position at each logged joint state and the trail of its last ``trail_s`` seconds (at most 10 Hz)."""
    pts = np.asarray(tcp, dtype=np.float64).reshape(-1, 3)
    ns = np.asarray(joint_ns, dtype=np.int64)
    rec.send_columns(ENTITY_TCP, indexes=[_time_column(rr, joint_ns, epoch)],
                     columns=rr.Points3D.columns(positions=pts).partition([1] * len(pts)))
    window = round(max(0.0, trail_s) * 1e9)
    last: int | None = None
    for k in range(len(ns)):
        if last is not None and ns[k] - last < 100_000_000 and k != len(ns) - 1:
            continue
        last = int(ns[k])
        lo = int(np.searchsorted(ns, ns[k] - window))
        if k - lo < 1:
            continue
        _set_time(rec, int(ns[k]), epoch)
        rec.log(ENTITY_TRAIL, rr.LineStrips3D([pts[lo: k + 1]], radii=0.003, colors=[240, 200, 40]))
