"""Profiles: typed, strictly validated YAML that selects and parameterises every stage.

A profile has the sections ``camera, perception, mapping, planner, robot, safety, run`` plus ``name``,
``description`` and ``extends``. Loading is strict: an unknown key is a :class:`ConfigError` naming its dotted path
and the nearest valid key; a wrong type or an out-of-range value names the key and what is allowed.
``extends: NAME`` starts from another profile; ``--set a.b.c=VALUE`` overrides (VALUE parsed as YAML).

Every field may carry limits in its metadata: ``lo``/``hi`` (inclusive), ``gt`` (exclusive lower bound).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import yaml

from follow.errors import ConfigError

SECTIONS = ("camera", "perception", "mapping", "planner", "robot", "safety", "run")


def limits(lo: float | None = None, hi: float | None = None, *, gt: float | None = None, unit: str = "",
           doc: str = "") -> dict[str, Any]:
    """Field metadata: inclusive range ``[lo, hi]`` and/or an exclusive lower bound ``gt``, the unit of the value
    (empty: dimensionless, or not a number) and a one-line meaning (``doc``, rendered into docs/profiles.md)."""
    return {"lo": lo, "hi": hi, "gt": gt, "unit": unit, "doc": doc}


def _f(default: Any, lo: float | None = None, hi: float | None = None, *, gt: float | None = None, unit: str = "",
       doc: str = "") -> Any:
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: default, metadata=limits(lo, hi, gt=gt, unit=unit, doc=doc))
    return field(default=default, metadata=limits(lo, hi, gt=gt, unit=unit, doc=doc))


Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Row4 = tuple[float, float, float, float]
Mat4 = tuple[Row4, Row4, Row4, Row4]


# ---------------------------------------------------------------- camera
@dataclass(frozen=True)
class CameraConfig:
    """Where frames come from.

    ``synthetic`` renders a Kinect v2 scene with a scripted fingertip; ``mcap`` plays a recording (``path``);
    ``kinect2`` / ``realsense`` are live devices.
    """

    type: Literal["synthetic", "mcap", "bag", "kinect2", "realsense"] = _f(
        "synthetic", doc="the camera backend: a rendered scene, a recording (MCAP or ROS bag, `path`), or a live "
                         "Kinect v2 / RealSense")
    scenario: Literal["thesis-xyz", "lissajous", "steps", "still", "teleport", "open-hand-wave", "point-rotate",
                      "enter-leave", "furniture", "point-still"] = _f(
        "thesis-xyz", doc="synthetic: the scripted fingertip motion (follow/cameras/scenarios.py)")
    duration_s: float | None = _f(None, gt=0.0, hi=3600.0, unit="s",
                                  doc="stream length: synthetic, the frames stamped before it (null: the scenario's "
                                      "own length); kinect2 / realsense, stop after it (null: until stopped)")
    fps_hz: float = _f(30.0, gt=0.0, hi=120.0, unit="Hz",
                       doc="frame rate of the synthetic camera and of a RealSense stream; a paced stream (`realtime`) "
                           "drops frames more than 1/fps_hz late")
    seed: int = _f(0, 0, 2**31 - 1, doc="synthetic: seed of the depth noise (frame k's noise is drawn from seed and k)")
    noise_scale: float = _f(1.0, 0.0, 10.0, doc="synthetic: multiplier of every Kinect-like noise strength (0: no "
                                                "noise, only the range limits)")
    path: str | None = _f(None, doc="mcap / bag: the recording to play; realsense: a RealSense .bag to play instead "
                                    "of a device")
    depth_topic: str | None = _f(None, doc="mcap / bag: the depth topic to play (null: chosen by schema)")
    serial: str | None = _f(None, doc="kinect2 / realsense: the device's serial number (null: the first one found)")
    pipeline: Literal["cpu", "opengl", "opencl", "cuda"] = _f("cpu", doc="kinect2: libfreenect2's depth pipeline")
    depth_topic_name: str = _f("/kinect2/sd/image_depth_rect",
                               doc="the depth topic `follow record` and a live run with depth write (rvl: this "
                                   "+ /compressedDepth)")
    info_topic_name: str = _f("/kinect2/sd/camera_info", doc="the sensor_msgs/CameraInfo topic written beside it")
    realtime: bool = _f(False, doc="pace a recorded or synthetic stream at its own clock, dropping (and counting) "
                                   "frames the consumer is late for")
    registered_color: bool = _f(False, doc="kinect2: also record colour registered to the depth image")
    # how `follow record` stores that colour: "raw" bgra8 sensor_msgs/Image (868 KB a frame), or "jpeg"
    # CompressedImage "bgr8; jpeg compressed bgr8" on <colour topic>/compressed (≈ 48 KB, ≈ 2 ms CPU; lossy)
    color_format: Literal["raw", "jpeg"] = _f(
        "raw", doc="how `follow record` stores that colour: raw bgra8 sensor_msgs/Image, or jpeg CompressedImage "
                   "(lossy)")
    color_jpeg_quality: int = _f(90, 1, 100, doc="JPEG quality of `color_format: jpeg`")
    # how `follow record` stores depth: "raw" sensor_msgs/Image, or "rvl" lossless compressedDepth (≈40 % smaller files)
    depth_format: Literal["raw", "rvl"] = _f(
        "raw", doc="how `follow record` stores depth: raw sensor_msgs/Image, or rvl lossless compressedDepth "
                   "CompressedImage")
    stream_width_px: int = _f(0, 0, 4096, unit="px", doc="realsense: depth stream width (0: the device's default)")
    stream_height_px: int = _f(0, 0, 4096, unit="px", doc="realsense: depth stream height (0: the device's default)")
    timeout_s: float = _f(5.0, gt=0.0, hi=120.0, unit="s", doc="kinect2 / realsense: no frame this long is an error")


# ---------------------------------------------------------------- perception
@dataclass(frozen=True)
class CropConfig:
    """Depth limits (kinect2_bridge's min_depth / max_depth), metres along the optical axis."""

    enabled: bool = _f(True, doc="keep only points between min_depth_m and max_depth_m")
    min_depth_m: float = _f(0.5, 0.0, 20.0, unit="m", doc="nearest depth kept (below max_depth_m)")
    max_depth_m: float = _f(1.85, gt=0.0, hi=20.0, unit="m", doc="farthest depth kept")


@dataclass(frozen=True)
class VoxelConfig:
    """PCL VoxelGrid: one centroid per occupied cube of side ``leaf_m``."""

    enabled: bool = _f(False, doc="run the VoxelGrid")
    leaf_m: float = _f(0.01, 0.0005, 1.0, unit="m", doc="side of a voxel")


@dataclass(frozen=True)
class RorConfig:
    """PCL RadiusOutlierRemoval: keep points with at least ``min_neighbors`` others within ``radius_m``."""

    enabled: bool = _f(False, doc="run the RadiusOutlierRemoval")
    radius_m: float = _f(0.02, gt=0.0, hi=2.0, unit="m", doc="neighbourhood radius")
    min_neighbors: int = _f(14, 1, 10000, unit="points", doc="neighbours a point needs within radius_m to be kept")


@dataclass(frozen=True)
class SorConfig:
    """PCL StatisticalOutlierRemoval: meanK = ``k``, stddev multiplier = ``std_mul``."""

    enabled: bool = _f(False, doc="run the StatisticalOutlierRemoval")
    k: int = _f(25, 1, 1000, unit="points", doc="neighbours of each point its mean distance is taken over (PCL meanK)")
    std_mul: float = _f(1.0, 0.0, 100.0, doc="points farther than mean + std_mul × stddev of those distances are "
                                             "removed (PCL stddev multiplier)")
    threads: int = _f(1, 1, 64, unit="threads", doc="threads that search the neighbours at once (the same kept set at "
                                                    "any count; 1 leaves the other cores to the control loop)")


@dataclass(frozen=True)
class NearestConfig:
    """How the target is chosen from the filtered cloud.

    ``raw``: the point nearest the camera (Euclidean distance, as the thesis). ``robust``: the nearest surface point
    with at least ``min_support`` valid points within ``support_radius_m``, refined over ``refine_radius_m``.
    The support needed also scales with depth: at least ``min_support_fraction`` of the points an ideal surface facing
    the camera would give within the radius at that depth. ``border_margin_px``: candidates this close to the image
    border are not chosen (fast backend; fragments cut by the border).
    """

    method: Literal["raw", "robust"] = _f("raw", doc="raw: the point nearest the camera; robust: the nearest "
                                                     "supported surface point, refined")
    support_radius_m: float = _f(0.015, gt=0.0, hi=0.5, unit="m", doc="robust: radius the support is counted in")
    min_support: int = _f(30, 1, 100000, unit="points", doc="robust: valid points a candidate needs within "
                                                            "support_radius_m")
    refine_radius_m: float = _f(0.008, 0.0, 0.5, unit="m", doc="robust: the target is refined over the points "
                                                               "within this radius (0: no refinement)")
    min_confidence: float = _f(0.0, 0.0, 1.0, doc="robust: a target with a lower confidence (0.5 at exactly the "
                                                  "support needed, 1 at twice it) is refused")
    min_support_fraction: float = _f(0.0, 0.0, 1.0, doc="robust: the support needed is at least this fraction of "
                                                        "what an ideal camera-facing surface gives at that depth")
    border_margin_px: int = _f(0, 0, 1000, unit="px", doc="fast backend: candidates this close to the image border "
                                                          "are not chosen")


@dataclass(frozen=True)
class TrackingConfig:
    """Follow one fingertip of a hand, or nothing.

    Applies where the target is the fast backend's robust point on the image (``backend: fast``, ``nearest.method:
    robust``, no voxel/ror/sor stage); elsewhere (the exact chain, ``follow filter``) it is ignored.

    The candidates are the frame's fingertips (:mod:`follow.perception.fingertips`): ends of structures at most
    ``finger_width_m`` wide that stay that narrow for ``finger_length_m`` behind their tip; heads, shoulders, palms,
    furniture and walls are wider and are never candidates. At most ``max_candidates``, at least ``separation_m``
    apart, within ``window_m`` of the nearest one's range.

    A new tip (the nearest candidate) is taken only after it has been matched in every frame for ``acquire_s``. The
    followed tip's match is the candidate nearest to where it is predicted (its last position plus its velocity),
    within ``gate_radius_m``. It is kept unless another candidate is nearer to the camera by more than
    ``switch_margin_m`` for ``switch_frames`` consecutive frames; a followed tip with no match is coasted (no target,
    the arm holds) for ``lost_s``, then dropped.
    """

    enabled: bool = _f(False, doc="follow one fingertip of a hand (or nothing) instead of the nearest supported point")
    switch_margin_m: float = _f(0.015, 0.0, 0.5, unit="m", doc="how much nearer another candidate must be to take "
                                                               "over (below window_m)")
    switch_frames: int = _f(3, 1, 1000, unit="frames", doc="consecutive frames it must stay that much nearer")
    gate_radius_m: float = _f(0.04, gt=0.0, hi=1.0, unit="m", doc="the followed tip's match is the candidate nearest "
                                                                  "to its predicted position, within this distance "
                                                                  "(≥ separation_m)")
    separation_m: float = _f(0.02, gt=0.0, hi=0.5, unit="m", doc="candidates are at least this far apart (3-D)")
    window_m: float = _f(0.05, gt=0.0, hi=1.0, unit="m", doc="candidates lie within this of the nearest one's range")
    max_candidates: int = _f(8, 1, 64, unit="candidates", doc="at most this many candidates a frame")
    acquire_s: float = _f(0.0, 0.0, 10.0, unit="s", doc="a new fingertip is followed only after it has been matched "
                                                        "in every frame for this long (0: at once; otherwise at "
                                                        "least one frame period)")
    lost_s: float = _f(0.0, 0.0, 10.0, unit="s", doc="a followed tip with no match is coasted (no target) this long "
                                                     "before it is dropped (0: dropped at once)")
    fingertips: bool = _f(False, doc="candidates are fingertips by their 3-D shape (false: the local nearest "
                                     "supported points, any shape)")
    finger_width_m: float = _f(0.035, 0.01, 0.1, unit="m", doc="fingertips: the widest a finger may be")
    finger_length_m: float = _f(0.03, 0.015, 0.1, unit="m", doc="fingertips: how far behind its tip a finger must "
                                                                "stay that narrow")
    min_tip_fraction: float = _f(0.2, 0.0, 1.0, doc="fingertips: the least surface within 15 mm of a tip, as a "
                                                    "fraction of a camera-facing disc (below: a stray pixel)")

    def __post_init__(self) -> None:
        if self.enabled and self.window_m <= self.switch_margin_m:
            raise ConfigError(f"perception.tracking.window_m ({self.window_m:g} m) must exceed "
                              f"perception.tracking.switch_margin_m ({self.switch_margin_m:g} m)",
                              "a followed tip farther than the window is no candidate: raise window_m")
        if self.enabled and self.gate_radius_m < self.separation_m:
            raise ConfigError(f"perception.tracking.gate_radius_m ({self.gate_radius_m:g} m) must be at least "
                              f"perception.tracking.separation_m ({self.separation_m:g} m)",
                              "one fingertip's candidate may lie anywhere within separation_m of it: raise "
                              "gate_radius_m (range separation_m … 1 m)")


@dataclass(frozen=True)
class PerceptionConfig:
    """Cloud filters and target choice. ``exact`` follows PCL's semantics; ``fast`` works on the organized image."""

    backend: Literal["exact", "fast"] = _f("exact", doc="exact: PCL's semantics on the cloud; fast: works on the "
                                                        "organized depth image")
    crop: CropConfig = field(default_factory=CropConfig)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    ror: RorConfig = field(default_factory=RorConfig)
    sor: SorConfig = field(default_factory=SorConfig)
    nearest: NearestConfig = field(default_factory=NearestConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)


# ---------------------------------------------------------------- mapping
@dataclass(frozen=True)
class SmoothingConfig:
    """Target smoothing before planning: none, One Euro (Casiez 2012), a constant-velocity Kalman filter, or the
    speed-adaptive predictor (``adaptive``: the One Euro low-pass whose prediction fades in with speed).

    Cutoffs stay at or below 60 Hz, the Nyquist frequency of the fastest camera rate a profile accepts
    (``camera.fps_hz`` ≤ 120 Hz); ``predict_full_speed_m_s`` must not be below ``predict_min_speed_m_s``.
    """

    type: Literal["none", "one_euro", "kalman", "adaptive"] = _f(
        "none", doc="the smoother applied to the mapped goal position")
    min_cutoff_hz: float = _f(1.0, gt=0.0, hi=60.0, unit="Hz", doc="one_euro / adaptive: cutoff at rest (lower: "
                                                                   "less jitter)")
    beta: float = _f(0.0, 0.0, 1000.0, unit="Hz/(m/s)", doc="one_euro / adaptive: cutoff rise with speed, f_c = "
                                                            "min_cutoff_hz + beta × speed (higher: less lag in "
                                                            "motion)")
    d_cutoff_hz: float = _f(1.0, gt=0.0, hi=60.0, unit="Hz", doc="one_euro / adaptive: cutoff of the speed "
                                                                 "(adaptive: velocity) estimate at rest")
    d_beta: float = _f(0.0, 0.0, 1000.0, unit="Hz/(m/s)", doc="adaptive: rise of the velocity estimate's cutoff "
                                                              "with speed")
    predict_min_speed_m_s: float = _f(0.03, 0.0, 10.0, unit="m/s", doc="adaptive: no prediction at or below this "
                                                                       "speed (above the noise's own)")
    predict_full_speed_m_s: float = _f(0.08, 0.0, 10.0, unit="m/s", doc="adaptive: the full prediction from this "
                                                                        "speed on (smoothstep in between)")
    process_accel_m_s2: float = _f(2.0, gt=0.0, hi=1000.0, unit="m/s²", doc="kalman: standard deviation of the "
                                                                            "target's white acceleration")
    measurement_noise_m: float = _f(0.002, gt=0.0, hi=1.0, unit="m", doc="kalman: standard deviation of a measured "
                                                                         "position")
    predict_s: float = _f(0.0, 0.0, 1.0, unit="s", doc="kalman / adaptive: predict the output this much further "
                                                       "ahead (on top of the arm's command → motion delay)")

    def __post_init__(self) -> None:
        if self.predict_full_speed_m_s < self.predict_min_speed_m_s:
            raise ConfigError(f"mapping.smoothing.predict_full_speed_m_s ({self.predict_full_speed_m_s:g} m/s) must "
                              f"be ≥ mapping.smoothing.predict_min_speed_m_s ({self.predict_min_speed_m_s:g} m/s)",
                              "the prediction fades in between the two speeds: raise predict_full_speed_m_s")


@dataclass(frozen=True)
class MappingConfig:
    """Camera → robot: the goal is the start TCP plus ``axis_map`` · (target − first target).

    ``extrinsic`` (4×4 T_base_camera), when given, replaces ``axis_map`` by its rotation (``mode: relative``) or maps
    the target point itself (``mode: absolute``). ``deadband_m``: a new goal only when the target moved this far.
    """

    axis_map: Mat3 = field(default=((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)), metadata=limits(
        doc="3×3 rotation, Δp_robot = axis_map · Δp_camera (default: the thesis' set-up)"))
    extrinsic: Mat4 | None = field(default=None, metadata=limits(
        unit="m", doc="4×4 T_base_camera (row-major, translation in m); replaces axis_map (null: none)"))
    mode: Literal["relative", "absolute"] = _f("relative", doc="relative: the target's motion since the first frame "
                                                              "moves the start TCP; absolute: the extrinsic maps the "
                                                              "target point itself")
    scale: float = _f(1.0, gt=0.0, hi=10.0, doc="relative: multiplier of the mapped motion")
    deadband_m: float = _f(0.01, 0.0, 0.5, unit="m", doc="a new goal only when the target moved this far")
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)


# ---------------------------------------------------------------- planner
@dataclass(frozen=True)
class PlannerConfig:
    """Goal → joint setpoints every control cycle.

    ``direct``: IK of the goal (nearest branch) as the setpoint. ``cartesian``: MoveIt computeCartesianPath
    semantics (``eef_step_m``, ``jump_threshold``). ``timeparam``: the same path time-parameterised (toppra).
    ``servo``: online jerk-limited tracking (ruckig). ``waypoint_tolerance_rad``: when ``cartesian`` moves on to the
    next waypoint; ``accel_margin``: the fraction of the acceleration limit toppra plans with; ``goal_extrapolation_s``:
    how long ``servo`` carries a goal on at its estimated velocity (0: it stops at each goal).
    """

    type: Literal["direct", "cartesian", "timeparam", "servo"] = _f("direct", doc="the planner (follow/planning/)")
    eef_step_m: float = _f(0.01, gt=0.0, hi=0.5, unit="m", doc="cartesian / timeparam: largest position step between "
                                                               "path waypoints")
    jump_threshold: float = _f(1.7, 0.0, 100.0, doc="cartesian / timeparam: a joint step larger than this × the mean "
                                                    "step ends the path (0: no test)")
    velocity_scaling: float = _f(1.0, gt=0.0, hi=1.0, doc="timeparam / servo: fraction of the envelope's joint speed "
                                                          "limits planned with")
    acceleration_scaling: float = _f(1.0, gt=0.0, hi=1.0, doc="timeparam / servo: fraction of the envelope's joint "
                                                              "acceleration limit planned with")
    max_jerk_rad_s3: float = _f(100.0, gt=0.0, hi=100000.0, unit="rad/s³", doc="servo: joint jerk limit")
    waypoint_tolerance_rad: float = _f(0.01, gt=0.0, hi=1.0, unit="rad",
                                       doc="cartesian: the next waypoint once every joint is this close to the current "
                                           "one")
    accel_margin: float = _f(0.8, gt=0.0, hi=1.0, doc="timeparam: fraction of the acceleration limit toppra plans with")
    goal_extrapolation_s: float = _f(0.0, 0.0, 1.0, unit="s", doc="servo: how long a goal is carried on at its "
                                                                  "estimated velocity (0: stop at each goal)")


# ---------------------------------------------------------------- robot
@dataclass(frozen=True)
class RobotConfig:
    """The arm: model (DH table), backend, start joints and servoJ behaviour."""

    type: Literal["sim", "rtde"] = _f("sim", doc="sim: the simulated UR; rtde: a real UR controller over ur_rtde")
    model: Literal["UR3", "UR5", "UR10", "UR3e", "UR5e", "UR10e"] = _f("UR5", doc="the arm's kinematics (DH table) "
                                                                                  "and joint limits")
    host: str | None = _f(None, doc='rtde: the controller, "HOST" or "rtde://HOST"')
    control_period_s: float = _f(0.002, 0.001, 0.05, unit="s", doc="control period of the simulator (a live rtde "
                                                                   "session runs at the controller's rate)")
    q_start_deg: Vec6 = field(default=(30.0, -90.0, 90.0, -90.0, -90.0, 0.0), metadata=limits(
        unit="°", doc="start joints of a replay and of --move-to-start; a synthetic recording's reference starts at "
                      "their TCP"))
    max_joint_speed_rad_s: float = _f(math.pi, gt=0.0, hi=2 * math.pi, unit="rad/s",
                                      doc="joint speed limit (the lower of this and the model's)")
    max_joint_accel_rad_s2: float = _f(15.0, gt=0.0, hi=100.0, unit="rad/s²", doc="joint acceleration limit")
    # servoJ's lookahead and gain (URScript manual ranges); the defaults are UR's own client library's and ROS drivers'
    servoj_lookahead_s: float = _f(0.03, 0.03, 0.2, unit="s", doc="servoJ lookahead time (sent to a real UR; the "
                                                                  "simulated arm's law uses it too)")
    servoj_gain: float = _f(2000.0, 100.0, 2000.0, doc="servoJ gain (sent to a real UR; the simulated arm's law uses "
                                                       "it too)")
    # the simulated arm: "servoj" answers as a UR's servoJ does (transport delay, then the lookahead/gain law, joint
    # speed and acceleration limits: follow/servoj.py); "ideal" moves the instant it is told (within
    # the profile's speed and acceleration limits) after a pure delay of sim_latency_s
    sim_plant: Literal["servoj", "ideal"] = _f("servoj", doc="sim: servoj answers as a UR's servoJ does; ideal moves "
                                                             "as told after a pure delay of sim_latency_s")
    # command → motion delay of the simulated arm, s: ≈ 35 ms on a UR5 (field reports). For "servoj" it is the
    # transport delay plus the lookahead (the law's lag), so it must be ≥ servoj_lookahead_s
    sim_latency_s: float = _f(0.035, 0.0, 0.5, unit="s", doc="sim: command → motion delay of the simulated arm "
                                                             "(servoj: ≥ servoj_lookahead_s)")
    # the arm's command → motion delay that the lead bound and the target prediction use, s: None (default)
    # identifies it online from the robot's own feedback (follow/latency.py); a number fixes it
    arm_delay_s: float | None = _f(None, 0.0, 0.5, unit="s", doc="the arm's command → motion delay the lead bound "
                                                                 "and the prediction use (null: identified online)")
    q_min_deg: Vec6 | None = field(default=None, metadata=limits(
        unit="°", doc="lower joint limits, narrowing the model's (null: the model's)"))
    q_max_deg: Vec6 | None = field(default=None, metadata=limits(
        unit="°", doc="upper joint limits, narrowing the model's (null: the model's)"))
    # rtde backend (host: "HOST" or "rtde://HOST"; the ports are UR's fixed 29999 / 30003 / 30004)
    rtde_frequency_hz: float | None = _f(None, gt=0.0, hi=500.0, unit="Hz",
                                         doc="rtde: servo rate (null: 500 on e-Series, 125 on CB3)")
    rtde_watchdog_hz: float = _f(20.0, 1.0, 500.0, unit="Hz", doc="rtde: the program stops after 1/f s without a "
                                                                  "command")
    rtde_connect_timeout_s: float = _f(2.0, gt=0.0, hi=60.0, unit="s", doc="rtde: longest wait for the controller to "
                                                                           "answer when connecting")
    rtde_data_timeout_s: float = _f(0.05, gt=0.0, hi=5.0, unit="s", doc="rtde: no fresh RTDE package this long is "
                                                                        "an error")
    rtde_servo_stop_accel_m_s2: float = _f(10.0, gt=0.0, hi=40.0, unit="m/s²", doc="rtde: deceleration of the "
                                                                                   "servoStop that ends a session")


# ---------------------------------------------------------------- safety
@dataclass(frozen=True)
class SafetyConfig:
    """The envelope every command passes, whatever the planner."""

    workspace_min_m: Vec3 = field(default=(-0.8, -0.8, 0.05), metadata=limits(
        unit="m", doc="lower corner of the TCP box, robot base frame"))
    workspace_max_m: Vec3 = field(default=(0.8, 0.8, 1.0), metadata=limits(
        unit="m", doc="upper corner of the TCP box, robot base frame"))
    max_tcp_speed_m_s: float = _f(0.25, gt=0.0, hi=1.0, unit="m/s", doc="TCP speed cap, on the commands and on the "
                                                                        "arm's measured motion")
    joint_limit_margin_rad: float = _f(0.05, 0.0, 1.0, unit="rad", doc="setpoints are clamped this far inside the "
                                                                       "joint limits")
    joint_velocity_fraction: float = _f(0.95, gt=0.0, hi=1.0, doc="fraction of the joint speed limits the envelope "
                                                                  "allows")
    joint_accel_fraction: float = _f(0.95, gt=0.0, hi=1.0, doc="fraction of robot.max_joint_accel_rad_s2 the "
                                                               "envelope allows")
    singularity_slow_from: float = _f(17.0, gt=1.0, hi=1e6, doc="Jacobian condition number from which motion toward "
                                                                "a singularity slows (below singularity_halt_at)")
    singularity_halt_at: float = _f(30.0, gt=1.0, hi=1e6, doc="Jacobian condition number at which it halts")
    stale_target_s: float = _f(0.1, gt=0.0, hi=10.0, unit="s", doc="no fresh target for this long: the arm "
                                                                   "decelerates to rest")
    workspace_margin_m: float = _f(0.01, 0.0, 0.2, unit="m", doc="setpoints are clamped into the box shrunk by this")


# ---------------------------------------------------------------- run
@dataclass(frozen=True)
class RunConfig:
    """Pacing: ``rate`` 0 plays as fast as possible (simulated time follows the recording), 1.0 real time."""

    rate: float = _f(0.0, 0.0, 100.0, unit="× real time", doc="replay pacing (0: as fast as possible)")
    max_frames: int | None = _f(None, 1, 10**9, unit="frames", doc="replay: stop after this many frames (null: all)")
    log_every_cycle: bool = _f(True, doc="live: write every control cycle to the run (false: the newest one each "
                                         "time the loop's log is drained)")
    # live loop (`follow follow`): no target for this long ends the session with a controlled stop (None: never)
    target_loss_stop_s: float | None = _f(2.0, gt=0.0, hi=3600.0, unit="s",
                                          doc="live: no target for this long ends the session with a controlled "
                                              "stop (null: never)")
    # live: the perception, capture and recording threads' CPU share beside other work on the host (Linux nice)
    engine_nice: int = _f(-5, -20, 19, unit="nice",
                          doc="live: nice of the session's perception, capture and recording threads (below 0 "
                              "needs root or CAP_SYS_NICE; without it they keep the current nice, said in the log)")
    # the 3-D scene every run carries (follow/formats/scene.py; docs/scene.md)
    scene: bool = _f(True, doc="write the 3-D scene into the run: /robot_description (URDF), /tf_static, /tf, the "
                               "camera frame, target and goal spheres, a decimated point cloud")
    scene_tf_rate_hz: float = _f(50.0, 0.0, 1000.0, unit="Hz",
                                 doc="at most this many /tf a second (the joint states' stamps; 0: every joint state)")
    scene_cloud_rate_hz: float = _f(1.0, 0.0, 30.0, unit="Hz",
                                    doc="point clouds of the frame (/follow/cloud) a second (0: none)")
    scene_cloud_stride: int = _f(8, 1, 64, unit="px", doc="the cloud keeps every n-th pixel of each row and column")
    scene_meshes: bool = _f(True, doc="embed UR's link meshes (/follow/robot_meshes, once: 0.1-0.7 MB) for the "
                                      "UR3/5/10 when the follow[meshes] extra is installed; else the URDF's "
                                      "primitives are the arm")


@dataclass(frozen=True)
class Profile:
    """A whole, resolved profile."""

    name: str = _f("default", doc="the profile's name (a file that sets none: its file name without .yaml)")
    description: str = _f("", doc="one line for `follow profiles list` (not inherited through extends)")
    camera: CameraConfig = field(default_factory=CameraConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists for tuples), suitable for YAML/JSON."""
        plain: dict[str, Any] = _plain(dataclasses.asdict(self))
        return plain

    def to_yaml(self) -> str:
        """The resolved profile as YAML text (what recordings and runs store)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def replace(self, **changes: Any) -> Profile:
        """A copy with whole sections replaced."""
        return dataclasses.replace(self, **changes)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


# ---------------------------------------------------------------- strict building
def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_describe(a) for a in options) + " or null"
    if origin is tuple:
        items = typing.get_args(tp)
        return f"a list of {len(items)} × {_describe(items[0])}"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(tp, str(tp))


def _show(value: Any, limit: int = 80) -> str:
    """``repr(value)`` for a message: shortened, and safe for integers too long to print."""
    try:
        text = repr(value)
    except ValueError:  # an integer beyond Python's int → str digit limit
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _convert(tp: Any, value: Any, path: str, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, path, meta)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            near = difflib.get_close_matches(str(value), [str(a) for a in allowed], n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"{path}: {_show(value)} is not allowed{hint}", f"use one of {', '.join(map(repr, allowed))}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{path}: expected {_describe(tp)}, got {_show(value)}", "fix the value in the profile or --set")
        return tuple(_convert(a, v, f"{path}[{i}]", meta) for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping of keys, got {_show(value)}", "write the section as key: value lines")
        return build(typing.cast(type, tp), value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {_show(value)}", "write true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {_show(value)}", _range_text(meta) or "write a whole number")
        _check_range(value, path, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {_show(value)}", _range_text(meta) or "write a number")
        try:
            number = float(value)
        except OverflowError:
            raise ConfigError(f"{path}: {_show(value)} is too large for a number",
                              _range_text(meta) or "write a finite number") from None
        if not math.isfinite(number):
            raise ConfigError(f"{path}: {_show(value)} is not a finite number", _range_text(meta) or "write a finite number")
        _check_range(number, path, meta)
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {_show(value)}", "quote the value")
        return value
    raise ConfigError(f"{path}: unsupported value {_show(value)}", "check the profile against `follow profiles show`")


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi, gt, unit = meta.get("lo"), meta.get("hi"), meta.get("gt"), meta.get("unit", "")
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if lo is not None:
        parts.append(f">= {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    if not parts:
        return ""
    return "allowed: " + " and ".join(parts) + (f" {unit}" if unit else "")


def _check_range(value: float, path: str, meta: dict[str, Any]) -> None:
    lo, hi, gt = meta.get("lo"), meta.get("hi"), meta.get("gt")
    bad = (lo is not None and value < lo) or (hi is not None and value > hi) or (gt is not None and value <= gt)
    if bad:
        raise ConfigError(f"{path}: {_show(value)} is out of range", _range_text(meta))


def build(cls: type, data: dict[str, Any], path: str = "") -> Any:
    """Build dataclass ``cls`` from ``data`` strictly (unknown keys, types and ranges checked)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{path}.{key}" if path else str(key)
        if key not in fields:
            near = difflib.get_close_matches(str(key), list(fields), n=1, cutoff=0.5)
            hint = f"did you mean {'.'.join(filter(None, [path, near[0]]))!r}?" if near else ""
            raise ConfigError(f"unknown profile key {dotted!r}", hint or f"valid keys here: {', '.join(fields)}")
        kwargs[key] = _convert(hints[key], value, dotted, dict(fields[key].metadata))
    obj = cls(**kwargs)
    _cross_check(obj, path)
    return obj


def _cross_check(obj: Any, path: str) -> None:
    """Constraints between fields of one section."""
    if isinstance(obj, CropConfig) and obj.min_depth_m >= obj.max_depth_m:
        raise ConfigError(f"{path}.min_depth_m ({obj.min_depth_m}) must be below {path}.max_depth_m ({obj.max_depth_m})",
                          "lower min_depth_m or raise max_depth_m")
    if isinstance(obj, RobotConfig) and obj.sim_plant == "servoj" and obj.sim_latency_s < obj.servoj_lookahead_s - 1e-12:
        raise ConfigError(f"{path}.sim_latency_s {obj.sim_latency_s:g} s is shorter than the servo law's own lag "
                          f"({path}.servoj_lookahead_s {obj.servoj_lookahead_s:g} s)",
                          f"set {path}.sim_latency_s ≥ {obj.servoj_lookahead_s:g}, or {path}.sim_plant=ideal for an "
                          "arm that moves at once")
    if isinstance(obj, Profile) and obj.perception.tracking.enabled:
        frame_s = 1.0 / obj.camera.fps_hz
        for key in ("acquire_s", "lost_s"):
            value = getattr(obj.perception.tracking, key)
            if 0.0 < value < frame_s - 1e-9:
                raise ConfigError(f"perception.tracking.{key} ({value:g} s) is shorter than one camera frame "
                                  f"({frame_s:.4g} s at camera.fps_hz {obj.camera.fps_hz:g})",
                                  f"use 0 or a value from {frame_s:.4g} s to 10 s")
    if isinstance(obj, SafetyConfig):
        if obj.singularity_slow_from >= obj.singularity_halt_at:
            raise ConfigError(f"{path}.singularity_slow_from must be below {path}.singularity_halt_at",
                              "e.g. 17 and 30 as MoveIt Servo")
        if any(lo >= hi for lo, hi in zip(obj.workspace_min_m, obj.workspace_max_m, strict=True)):
            raise ConfigError(f"{path}.workspace_min_m must be below {path}.workspace_max_m on every axis",
                              "fix the workspace box")


# ---------------------------------------------------------------- loading
def profile_dirs() -> list[Path]:
    """Where profiles are looked up by name: $FOLLOW_PROFILE_PATH (os.pathsep separated), ./profiles, the shipped ones."""
    dirs = [Path(p) for p in os.environ.get("FOLLOW_PROFILE_PATH", "").split(os.pathsep) if p]
    dirs += [Path.cwd() / "profiles", Path(__file__).resolve().parent.parent / "profiles"]
    seen: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [s.resolve() for s in seen]:
            seen.append(d)
    return seen


def list_profiles() -> dict[str, Path]:
    """Shipped and local profiles by name (first directory wins)."""
    found: dict[str, Path] = {}
    for d in profile_dirs():
        for p in sorted(d.glob("*.yaml")):
            found.setdefault(p.stem, p)
    return found


def _find(name_or_path: str) -> Path:
    p = Path(name_or_path)
    try:
        is_path = p.suffix in (".yaml", ".yml") or p.exists()
        is_file = is_path and p.is_file()
    except (OSError, ValueError) as exc:  # a name with a NUL byte, or too long for the file system
        raise ConfigError(f"profile {_show(name_or_path)} is neither a profile name nor a usable path ({exc})",
                          "give a path to a YAML file or a profile name") from None
    if is_path:
        if not is_file:
            raise ConfigError(f"profile file {name_or_path!r} does not exist", "give a path to a YAML file or a profile name")
        return p
    known = list_profiles()
    if name_or_path in known:
        return known[name_or_path]
    near = difflib.get_close_matches(name_or_path, list(known), n=1)
    hint = f"did you mean {near[0]!r}? " if near else ""
    raise ConfigError(f"no profile named {name_or_path!r}", f"{hint}`follow profiles list` shows them: {', '.join(known)}")


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: not valid YAML ({getattr(exc, 'problem', exc)})", "fix the syntax") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read profile {path}: {exc}", "check the path and permissions") from None
    except (ValueError, RecursionError) as exc:  # an integer beyond Python's digit limit; absurdly deep nesting
        raise ConfigError(f"{path}: not a usable profile ({_show(str(exc))})", "fix the value in the file") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a profile must be a mapping of sections", "see `follow profiles show robust`")
    return data


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _raw(name_or_path: str, chain: tuple[str, ...] = ()) -> dict[str, Any]:
    path = _find(name_or_path)
    key = str(path.resolve())
    if key in chain:
        raise ConfigError(f"profile {path}: 'extends' loops back to itself", "remove the cycle")
    data = _read_yaml(path)
    data.setdefault("name", path.stem)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends must be a profile name, got {_show(parent)}", "write extends: NAME")
    sibling = path.parent / f"{parent}.yaml"
    try:
        target = str(sibling) if sibling.is_file() else parent
    except (OSError, ValueError):  # no file system takes this name: _find says so
        target = parent
    try:
        base = _raw(target, (*chain, key))
    except ConfigError as exc:
        if "extends" in exc.what:
            raise
        raise ConfigError(f"{path}: extends {_show(parent)}: {exc.what}", exc.fix) from None
    base.pop("description", None)
    return _merge(base, data)


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``a.b.c=VALUE`` into its key path and YAML value."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE", "e.g. --set perception.sor.k=30")
    key, _, raw = text.partition("=")
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"--set {text!r}: empty key", "e.g. --set perception.sor.k=30")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except (yaml.YAMLError, ValueError, RecursionError):
        value = raw
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``--set`` overrides to a copy of raw profile data (validation happens when building)."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for p in parts[:-1]:
            child = node.get(p)
            if not isinstance(child, dict):
                child = {}
                node[p] = child
            node = child
        node[parts[-1]] = value
    return out


def profile_from_dict(data: dict[str, Any], overrides: list[str] | None = None) -> Profile:
    """Build a profile from plain data (e.g. the copy stored in a recording), then apply overrides."""
    if not isinstance(data, dict):
        raise ConfigError(f"a profile must be a mapping of sections, got {_show(data)}", "see `follow profiles show robust`")
    data = apply_overrides(data, overrides or [])
    data.pop("extends", None)
    return typing.cast(Profile, build(Profile, data))


def load_profile(name_or_path: str = "robust", overrides: list[str] | None = None) -> Profile:
    """Load a profile by name or path, resolve ``extends``, apply ``--set`` overrides, validate strictly."""
    return profile_from_dict(_raw(name_or_path), overrides)
