"""Scripted fingertip motions for the synthetic camera (ground truth, camera optical frame, metres).

Every scenario starts with the fingertip still at :data:`TIP_HOME_M` and moves it smoothly: min-jerk segments
(``10s³ − 15s⁴ + 6s⁵``, zero velocity and acceleration at both ends) with still pauses between them, or, for
``lissajous``, a continuous three-axis curve faded in by a cosine ramp. Amplitudes are 0.10–0.12 m per axis and the
peak speed stays below 0.15 m/s, well under the robot's 0.25 m/s TCP cap. Past its script a scenario holds its last
position, so any ``duration_s`` is valid.

- ``thesis-xyz`` (24 s): like the thesis' pendant program — X out and back, then Y, then Z. The camera-frame
  excursions are (+X, +Y, −Z), i.e. +0.12 m along robot X, Z and Y under the default thesis axis map.
- ``lissajous`` (30 s): 0.10 / 0.15 / 0.07 Hz on X / Y / Z, amplitudes 0.10 / 0.08 / 0.10 m.
- ``steps`` (30 s): min-jerk steps between fixed offsets, each segment's duration sized to its length.
- ``still`` (10 s): motionless; only the sensor noise changes between frames.
- ``teleport`` (20 s): the fingertip jumps between fixed offsets 12–27 cm apart (held 2.5 s each), as when the
  tracked tip is lost and found elsewhere: the robot must cross each jump without outrunning its TCP speed cap.

The five-finger scenarios (:data:`HAND_SCENARIOS`, the hand model in :mod:`follow.cameras.hand`) script a person
instead: a body standing in an empty room with a chair, and a right hand whose tip to follow is the ground truth.
:meth:`Scenario.tip_m` is NaN where no hand is in view (:meth:`Scenario.hand_visible`), and
:meth:`Scenario.all_fingertips_m` lists all five fingertips.

- ``open-hand-wave`` (12 s): an open hand, palm towards the camera at ≈ 0.6 m, five fingers spread, the middle
  fingertip ≈ 7 mm nearer than the others and the palm; still 1.5 s, waves 2.4 s (±16 cm sideways and ±25° about
  the view axis at 1.67 Hz: fingertips at 2–3 m/s, 60–100 mm between 30 Hz frames), still 1.5 s, waves again, then
  the hand drops out of view to the left (8.0–8.6 s), the person walks out past the camera (the shoulder ≈ 0.6 m
  away) and from 9.9 s only the room is left, the chair's back 1.46 m away inside the crop.
- ``point-rotate`` (10 s): a pointing hand (index towards the camera, the other fingers curled, the thumb over them)
  at ≈ 0.82 m rolling ±30–45° about the finger and tilting ±20° while it moves ≤ 0.15 m/s; still 0–1.5, 4.0–5.5
  and 8.0–10 s.
- ``enter-leave`` (10 s): the empty room for 2 s; a person walks in (0.82 m away), raises a pointing hand into view
  (3.1–3.9 s), moves it smoothly (3.9–7.9 s, still 5.2–6.7 s), lowers it (7.9–8.6 s) and walks out (8.6–9.6 s).
- ``furniture`` (5 s): the empty room with the chair; never a hand (every ``tip_m`` row NaN).
- ``point-still`` (10 s): the pointing hand motionless at 0.9 m, the body behind it; only the sensor noise changes.

All functions are pure and vectorised over time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from follow.cameras.hand import (
    FOLLOWED,
    WRIST_LOCAL_M,
    BodyPose,
    HandPose,
    HandShape,
    SceneState,
    tips_local_m,
    tips_m,
)
from follow.errors import ConfigError
from follow.frames import CameraInfo

FloatArray = NDArray[np.float64]

#: Fingertip position at t = 0 in every scenario (camera optical frame, m): in front of the person, ~1.05 m away.
TIP_HOME_M: tuple[float, float, float] = (0.02, 0.03, 1.05)

#: Peak speed every step segment is sized for (m/s).
_STEP_PEAK_SPEED_M_S = 0.12
#: Peak speed of a min-jerk segment is this factor times distance / duration.
_MIN_JERK_PEAK = 1.875


def _min_jerk(s: FloatArray) -> FloatArray:
    """Min-jerk profile on normalised time ``s`` (clipped to [0, 1]) → fraction of the way, 0..1."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class _Segment:
    """One min-jerk move from ``start_m`` to ``end_m`` (offsets from home) during [t0_s, t0_s + duration_s]."""

    t0_s: float
    duration_s: float
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]


def _piecewise(segments: list[_Segment]) -> Callable[[FloatArray], FloatArray]:
    """Offset function (N,) s → (N, 3) m of a script of min-jerk segments; still before, between and after them."""
    starts = np.array([s.start_m for s in segments], dtype=np.float64)
    ends = np.array([s.end_m for s in segments], dtype=np.float64)
    t0 = np.array([s.t0_s for s in segments], dtype=np.float64)
    dur = np.array([s.duration_s for s in segments], dtype=np.float64)

    def offset(t_s: FloatArray) -> FloatArray:
        # The segment in force at t is the last one that has started (holding its end after it finishes).
        k = np.searchsorted(t0, t_s, side="right") - 1
        before = k < 0
        kk = np.clip(k, 0, len(segments) - 1)
        frac = _min_jerk((t_s - t0[kk]) / dur[kk])[:, None]
        out = starts[kk] + frac * (ends[kk] - starts[kk])
        out[before] = starts[0]
        return out

    return offset


def _script(moves: list[tuple[float, float, float]], t_first_s: float, pause_s: float,
            min_duration_s: float) -> tuple[list[_Segment], float]:
    """Chain moves to successive offsets (from zero), each sized to the peak speed, with pauses; returns the end."""
    segments: list[_Segment] = []
    t = t_first_s
    here = (0.0, 0.0, 0.0)
    for target in moves:
        dist_m = float(np.linalg.norm(np.subtract(target, here)))
        duration_s = max(min_duration_s, _MIN_JERK_PEAK * dist_m / _STEP_PEAK_SPEED_M_S)
        segments.append(_Segment(t, duration_s, here, target))
        t += duration_s + pause_s
        here = target
    return segments, t


def _thesis_xyz() -> Callable[[FloatArray], FloatArray]:
    a = 0.12
    moves: list[tuple[float, float, float]] = [
        (a, 0.0, 0.0), (0.0, 0.0, 0.0),
        (0.0, a, 0.0), (0.0, 0.0, 0.0),
        (0.0, 0.0, -a), (0.0, 0.0, 0.0),
    ]
    segments = [_Segment(1.5 + 3.5 * i, 2.5, (0.0, 0.0, 0.0) if i % 2 == 0 else moves[i - 1], m)
                for i, m in enumerate(moves)]
    return _piecewise(segments)


def _steps() -> Callable[[FloatArray], FloatArray]:
    moves: list[tuple[float, float, float]] = [
        (0.10, 0.0, 0.0), (0.10, 0.08, 0.0), (-0.05, 0.08, -0.10), (-0.10, -0.08, -0.05),
        (0.0, -0.10, 0.10), (0.08, 0.05, 0.05), (0.0, 0.0, 0.0),
    ]
    segments, _ = _script(moves, t_first_s=1.5, pause_s=1.5, min_duration_s=1.2)
    return _piecewise(segments)


def _teleport() -> Callable[[FloatArray], FloatArray]:
    jumps = np.array([(0.0, 0.0, 0.0), (0.12, 0.0, 0.0), (-0.05, 0.10, 0.0), (-0.05, -0.08, -0.10),
                      (0.10, 0.05, 0.08), (0.0, -0.10, 0.05), (0.08, 0.08, -0.08), (0.0, 0.0, 0.0)])
    hold_s = 2.5

    def offset(t_s: FloatArray) -> FloatArray:
        index = np.clip((np.asarray(t_s) // hold_s).astype(np.int64), 0, len(jumps) - 1)
        out: FloatArray = jumps[index]
        return out

    return offset


def _lissajous() -> Callable[[FloatArray], FloatArray]:
    freq_hz = np.array([0.10, 0.15, 0.07])
    amp_m = np.array([0.10, 0.08, 0.10])
    t_start_s, ramp_s = 1.0, 3.0

    def offset(t_s: FloatArray) -> FloatArray:
        tau = np.maximum(t_s - t_start_s, 0.0)
        fade = 0.5 * (1.0 - np.cos(np.pi * np.clip(tau / ramp_s, 0.0, 1.0)))
        out: FloatArray = fade[:, None] * amp_m * np.sin(2.0 * np.pi * freq_hz * tau[:, None])
        return out

    return offset


def _still() -> Callable[[FloatArray], FloatArray]:
    def offset(t_s: FloatArray) -> FloatArray:
        return np.zeros((t_s.shape[0], 3))

    return offset


# ---------------------------------------------------------------- the five-finger scenarios (a person's hand)

#: The 0.5–1.85 m depth crop (m) inside which a fingertip counts as in view.
CROP_M = (0.5, 1.85)


@dataclass(frozen=True)
class PersonTrack:
    """Poses of a scripted person at N times (optical frame, m).

    Attributes:
        shape: the hand's shape.
        body_xz_m: (N, 2) torso centre x and z (m); rows of NaN where the body is absent.
        palm_m: (N, 3) palm centres (m); NaN where the hand is absent.
        rotation: (N, 3, 3) hand rotations (columns a, u, n).
    """

    shape: HandShape
    body_xz_m: FloatArray
    palm_m: FloatArray
    rotation: FloatArray

    def fingertips_m(self) -> FloatArray:
        """(N, 5, 3) fingertips (thumb … little), m; NaN where the hand is absent."""
        return tips_m(self.shape, self.palm_m, self.rotation)

    def visible(self) -> NDArray[np.bool_]:
        """(N,) whether the tip to follow projects inside the Kinect v2 sd image and lies inside :data:`CROP_M`."""
        tip = self.fingertips_m()[:, FOLLOWED[self.shape], :]
        info = CameraInfo.kinect2_sd()
        with np.errstate(invalid="ignore", divide="ignore"):
            u = tip[:, 0] / tip[:, 2] * info.fx + info.cx
            v = tip[:, 1] / tip[:, 2] * info.fy + info.cy
            ok = ((tip[:, 2] >= CROP_M[0]) & (tip[:, 2] <= CROP_M[1]) & (u >= 0.0) & (u <= info.width - 1.0)
                  & (v >= 0.0) & (v <= info.height - 1.0))
        return np.asarray(ok & np.all(np.isfinite(tip), axis=1))

    def state(self, k: int) -> SceneState:
        """The scene at the k-th time."""
        body = None if not np.all(np.isfinite(self.body_xz_m[k])) else BodyPose(float(self.body_xz_m[k, 0]),
                                                                                float(self.body_xz_m[k, 1]))
        hand = None
        if np.all(np.isfinite(self.palm_m[k])):
            r = self.rotation[k]
            rot = tuple((float(r[i, 0]), float(r[i, 1]), float(r[i, 2])) for i in range(3))
            p = self.palm_m[k]
            hand = HandPose(self.shape, (float(p[0]), float(p[1]), float(p[2])), rot)  # type: ignore[arg-type]
        return SceneState(body, hand)


def _keys(t_s: FloatArray, times_s: ArrayLike, values: ArrayLike) -> FloatArray:
    """Keyframes ``values`` (K, D) at ``times_s`` (K,) s, min-jerk between consecutive ones, held outside → (N, D)."""
    tk = np.asarray(times_s, dtype=np.float64)
    vk = np.asarray(values, dtype=np.float64).reshape(len(tk), -1)
    k = np.clip(np.searchsorted(tk, t_s, side="right") - 1, 0, len(tk) - 1)
    k1 = np.minimum(k + 1, len(tk) - 1)
    span = np.where(k1 > k, tk[k1] - tk[k], 1.0)
    frac = np.where(k1 > k, _min_jerk((t_s - tk[k]) / span), 0.0)[:, None]
    out: FloatArray = vk[k] + frac * (vk[k1] - vk[k])
    return out


def _rot(axis: ArrayLike, angle_rad: FloatArray) -> FloatArray:
    """(N, 3, 3) rotations by ``angle_rad`` (N,) about the unit ``axis`` (3,) or (N, 3) (Rodrigues)."""
    ang = np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    k = np.broadcast_to(np.asarray(axis, dtype=np.float64), (ang.size, 3))
    kx = np.zeros((ang.size, 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(ang)[:, None, None], np.cos(ang)[:, None, None]
    out: FloatArray = np.eye(3)[None] + s * kx + (1.0 - c) * (kx @ kx)
    return out


def _log(r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Axis (N, 3) and angle (N,) rad of rotations (N, 3, 3) turning less than π."""
    ang = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    w = np.stack((r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]), axis=1)
    norm = np.linalg.norm(w, axis=1, keepdims=True)
    axis = np.where(norm > 1e-12, w / np.maximum(norm, 1e-300), np.array([1.0, 0.0, 0.0]))
    return axis, ang


def _frame(u: ArrayLike, n_hint: ArrayLike) -> FloatArray:
    """The hand rotation (3, 3), columns (a, u, n), with ``u`` as given and ``n`` the nearest to ``n_hint``."""
    uu = np.asarray(u, dtype=np.float64) / np.linalg.norm(u)
    n = np.asarray(n_hint, dtype=np.float64) - uu * float(np.dot(n_hint, uu))
    n /= np.linalg.norm(n)
    return np.column_stack((np.cross(uu, n), uu, n))


def _shoulder(body_xz_m: FloatArray) -> FloatArray:
    """(N, 3) right shoulders of bodies at ``body_xz_m`` (N, 2) (m)."""
    return np.stack([BodyPose(float(x), float(z)).right_shoulder_m() for x, z in body_xz_m]) if len(body_xz_m) \
        else np.zeros((0, 3))


#: The open hand at rest, palm towards the camera, fingers up, tilted 6° top-towards-the-camera so that the middle
#: fingertip leads the other fingertips and the palm by ≈ 7 mm.
OPEN_REST_ROT = _rot((1.0, 0.0, 0.0), np.array([math.radians(6.0)]))[0] @ _frame((0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
#: The pointing hand at rest: the index finger towards the camera, ~9° off its line of sight (like the single-finger
#: scene's), the palm facing down.
POINT_REST_ROT = _frame((-0.12, -0.10, -1.0), (0.0, 1.0, 0.0))
#: A right hand hanging at the side: fingers down, palm towards the thigh, thumb towards the camera.
HANG_ROT = _frame((0.0, 1.0, 0.0), (1.0, 0.0, 0.0))
#: The hanging hand's palm relative to the right shoulder (m): arm straight down (tip ≈ 0.73 m below the shoulder).
HANG_PALM_FROM_SHOULDER_M = (-0.02, 0.61, 0.0)

#: open-hand-wave: the wave's frequency (Hz), lateral amplitude (m) and wrist rotation about the view axis (deg).
WAVE_HZ = 1.0 / 0.6
WAVE_AMPLITUDE_M = 0.16
WAVE_ROLL_DEG = 25.0
#: open-hand-wave: the two waves' windows (s); the hand is still outside them until it leaves.
WAVE_WINDOWS_S = ((1.5, 3.9), (5.4, 7.8))


def _wave_envelope(t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(amplitude envelope 0..1, oscillation sin) of the waves at ``t_s``."""
    env = np.zeros_like(t_s)
    osc = np.zeros_like(t_s)
    ramp_s = 0.35
    for t0, t1 in WAVE_WINDOWS_S:
        inside = (t_s >= t0) & (t_s <= t1)
        e = np.minimum(_min_jerk((t_s - t0) / ramp_s), _min_jerk((t1 - t_s) / ramp_s))
        env = np.where(inside, e, env)
        osc = np.where(inside, np.sin(2.0 * np.pi * WAVE_HZ * (t_s - t0)), osc)
    return env, osc


def _open_hand_wave(t_s: FloatArray) -> PersonTrack:
    # The person steps towards the camera and to the left, then walks out past it (the shoulder ≈ 0.6 m away).
    body = _keys(t_s, [8.6, 9.2, 9.9], [[0.10, 0.90], [-0.15, 0.68], [-1.05, 0.64]])
    # The palm relative to the torso centre: raised in front of it, then dropped out of view to the left (8.0–8.6 s).
    rel = _keys(t_s, [8.0, 8.6], [[-0.16, -0.05, -0.30], [-0.66, 0.10, -0.25]])
    env, osc = _wave_envelope(t_s)
    rest = np.column_stack((body[:, 0], np.zeros_like(t_s), body[:, 1])) + rel
    # The wave: the hand swings sideways and turns about the view axis through its wrist, fingertips leading.
    turn = _rot((0.0, 0.0, 1.0), np.radians(WAVE_ROLL_DEG) * env * osc)
    pivot = rest + OPEN_REST_ROT @ np.asarray(WRIST_LOCAL_M)
    palm = pivot + np.einsum("nij,j->ni", turn, -(OPEN_REST_ROT @ np.asarray(WRIST_LOCAL_M)))
    palm[:, 0] += WAVE_AMPLITUDE_M * env * osc
    return PersonTrack("open", body, palm, turn @ OPEN_REST_ROT)


def _pointing(t_s: FloatArray, body: FloatArray, tip_m: FloatArray, roll_deg: FloatArray, tilt_x_deg: FloatArray,
              tilt_y_deg: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Palm (N, 3) and rotation (N, 3, 3) of a pointing hand whose index tip is at ``tip_m``, rolled about its finger
    axis, then tilted about the camera's x and y axes (deg)."""
    axis = POINT_REST_ROT[:, 1]
    rot = (_rot((1.0, 0.0, 0.0), np.radians(tilt_x_deg)) @ _rot((0.0, 1.0, 0.0), np.radians(tilt_y_deg))
           @ _rot(axis, np.radians(roll_deg)) @ POINT_REST_ROT)
    palm = tip_m - rot @ tips_local_m("point")[FOLLOWED["point"]]
    return palm, rot


#: point-rotate: keyframes (s) and the pointing tip's offset (m), roll about the finger (deg), tilts (deg).
POINT_ROTATE_HOME_M = (0.02, 0.03, 0.82)
_POINT_ROTATE_KEYS = ([0.0, 1.5, 4.0, 5.5, 8.0],
                      [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                       [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                       [0.10, -0.05, -0.05, 45.0, 0.0, 20.0],
                       [0.10, -0.05, -0.05, 45.0, 0.0, 20.0],
                       [-0.08, 0.06, 0.05, -30.0, 20.0, -15.0]])


def _point_rotate(t_s: FloatArray) -> PersonTrack:
    body = np.broadcast_to(np.array([0.05, 1.20]), (t_s.size, 2)).copy()
    k = _keys(t_s, *_POINT_ROTATE_KEYS)
    palm, rot = _pointing(t_s, body, np.asarray(POINT_ROTATE_HOME_M) + k[:, :3], k[:, 3], k[:, 4], k[:, 5])
    return PersonTrack("point", body, palm, rot)


def _point_still(t_s: FloatArray) -> PersonTrack:
    body = np.broadcast_to(np.array([0.05, 1.30]), (t_s.size, 2)).copy()
    zero = np.zeros_like(t_s)
    tip = np.broadcast_to(np.array([0.02, 0.03, 0.90]), (t_s.size, 3))
    palm, rot = _pointing(t_s, body, tip, zero, zero, zero)
    return PersonTrack("point", body, palm, rot)


#: enter-leave: the person walks in (2.0–3.1 s), raises the hand (3.1–3.9 s), moves it (3.9–5.2 s), holds it still
#: (5.2–6.7 s), moves it back (6.7–7.9 s), lowers it (7.9–8.6 s) and walks out (8.6–9.6 s).
ENTER_LEAVE_PRESENT_S = (2.0, 9.6)


def _enter_leave(t_s: FloatArray) -> PersonTrack:
    body = _keys(t_s, [2.0, 3.1, 8.6, 9.6], [[-0.95, 0.82], [0.05, 0.82], [0.05, 0.82], [1.00, 0.82]])
    raised = _keys(t_s, [3.1, 3.9, 7.9, 8.6], [[0.0], [1.0], [1.0], [0.0]])[:, 0]
    move = _keys(t_s, [3.9, 5.2, 6.7, 7.9], [[0.0, 0.0, 0.0, 0.0], [0.09, -0.06, 0.03, 25.0],
                                             [0.09, -0.06, 0.03, 25.0], [0.0, 0.0, 0.0, 0.0]])
    tip = np.column_stack((body[:, 0], np.zeros_like(t_s), body[:, 1])) + np.array([-0.08, 0.04, -0.26]) + move[:, :3]
    zero = np.zeros_like(t_s)
    palm_up, rot_up = _pointing(t_s, body, tip, move[:, 3], zero, 10.0 * move[:, 3] / 25.0)
    palm_down = _shoulder(body) + np.asarray(HANG_PALM_FROM_SHOULDER_M)
    axis, angle = _log(np.einsum("ji,njk->nik", HANG_ROT, rot_up))
    rot = HANG_ROT[None] @ _rot(axis, raised * angle)
    palm = palm_down + raised[:, None] * (palm_up - palm_down)
    absent = (t_s < ENTER_LEAVE_PRESENT_S[0]) | (t_s > ENTER_LEAVE_PRESENT_S[1])
    body[absent] = np.nan
    palm[absent] = np.nan
    return PersonTrack("point", body, palm, rot)


def _nobody(t_s: FloatArray) -> PersonTrack:
    nan = np.full((t_s.size, 3), np.nan)
    return PersonTrack("open", nan[:, :2].copy(), nan, np.broadcast_to(np.eye(3), (t_s.size, 3, 3)).copy())


@dataclass(frozen=True)
class Scenario:
    """A scripted fingertip motion.

    Attributes:
        name: the profile's ``camera.scenario`` value.
        default_duration_s: stream length when ``camera.duration_s`` is null (s).
        description: one line for humans.
        offset: for the single-finger scenarios, the fingertip's offset from :data:`TIP_HOME_M` over time (N,) s →
            (N, 3) m; None for the five-finger ones.
        person: for the five-finger scenarios (:data:`HAND_SCENARIOS`), the scripted person (body and hand poses
            over time); None for the single-finger ones, rendered by :mod:`follow.cameras.scene`.
    """

    name: str
    default_duration_s: float
    description: str
    offset: Callable[[FloatArray], FloatArray] | None = None
    person: Callable[[FloatArray], PersonTrack] | None = None

    def __post_init__(self) -> None:
        if (self.offset is None) == (self.person is None):
            raise ValueError(f"scenario {self.name!r}: give either a fingertip offset or a person, not both or neither")

    def _times(self, t_s: ArrayLike) -> FloatArray:
        return np.atleast_1d(np.asarray(t_s, dtype=np.float64)).reshape(-1)

    def tip_m(self, t_s: ArrayLike) -> FloatArray:
        """Ground-truth fingertip to follow at times ``t_s`` (s, scalar or (N,)) → (N, 3) camera optical frame (m).

        Rows are NaN where no hand is in view (:meth:`hand_visible` False): there is no tip to follow.
        """
        t = self._times(t_s)
        if self.offset is not None:
            return np.asarray(TIP_HOME_M, dtype=np.float64) + self.offset(t)
        assert self.person is not None
        track = self.person(t)
        out: FloatArray = track.fingertips_m()[:, FOLLOWED[track.shape], :]
        out[~track.visible()] = np.nan
        return out

    def hand_visible(self, t_s: ArrayLike) -> NDArray[np.bool_]:
        """(N,) whether a hand is in view at ``t_s`` (s): its tip to follow projects inside the Kinect v2 sd image
        and lies inside the 0.5–1.85 m depth crop. Always True for the single-finger scenarios."""
        t = self._times(t_s)
        if self.person is None:
            return np.ones(t.shape, dtype=np.bool_)
        return self.person(t).visible()

    def all_fingertips_m(self, t_s: ArrayLike) -> FloatArray:
        """Every fingertip of the hand at ``t_s`` (s) → (N, K, 3) optical frame (m): K = 5 (thumb, index, middle,
        ring, little; :data:`follow.cameras.hand.FINGERS`) for the five-finger scenarios, K = 1 (the index finger)
        for the single-finger ones. Rows are NaN where no hand is in view, like :meth:`tip_m`."""
        t = self._times(t_s)
        if self.person is None:
            return self.tip_m(t)[:, None, :]
        track = self.person(t)
        out = track.fingertips_m()
        out[~track.visible()] = np.nan
        return out

    def state_at(self, t_s: float) -> SceneState | None:
        """What the camera sees at ``t_s`` (s) in a five-finger scenario (body and hand poses); None for the
        single-finger ones."""
        if self.person is None:
            return None
        return self.person(self._times(t_s)).state(0)


#: The single-finger scenarios (the index finger pointing at the camera over a desk).
SCENARIOS: dict[str, Scenario] = {
    "thesis-xyz": Scenario("thesis-xyz", 24.0, "X out and back, then Y, then Z (the thesis' pendant program)",
                           _thesis_xyz()),
    "lissajous": Scenario("lissajous", 30.0, "continuous 3-axis Lissajous curve", _lissajous()),
    "steps": Scenario("steps", 30.0, "min-jerk steps between fixed points with pauses", _steps()),
    "teleport": Scenario("teleport", 20.0, "instant jumps of 12-27 cm between fixed points, 2.5 s apart", _teleport()),
    "still": Scenario("still", 10.0, "motionless fingertip (sensor noise only)", _still()),
}
#: The five-finger scenarios: a person's hand, with a body behind it, entering and leaving the view.
HAND_SCENARIOS: dict[str, Scenario] = {
    "open-hand-wave": Scenario("open-hand-wave", 12.0, "open hand, palm to the camera: still, two fast waves "
                               "(2-3 m/s), then the person walks out, leaving a chair in the crop",
                               person=_open_hand_wave),
    "point-rotate": Scenario("point-rotate", 10.0, "pointing hand rolling about the finger and tilting +-20 deg while "
                             "it moves slowly, with still windows", person=_point_rotate),
    "enter-leave": Scenario("enter-leave", 10.0, "empty room, a person enters, raises a pointing hand, moves it, "
                            "lowers it and leaves", person=_enter_leave),
    "furniture": Scenario("furniture", 5.0, "empty room with a chair in the crop, never a hand", person=_nobody),
    "point-still": Scenario("point-still", 10.0, "motionless five-finger pointing hand (sensor noise only)",
                            person=_point_still),
}
#: Every scenario by name: :data:`SCENARIOS` and :data:`HAND_SCENARIOS`.
ALL_SCENARIOS: dict[str, Scenario] = {**SCENARIOS, **HAND_SCENARIOS}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (any of :data:`ALL_SCENARIOS`); :class:`ConfigError` naming them otherwise."""
    try:
        return ALL_SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"camera.scenario: no scenario named {name!r}",
                          f"use one of {', '.join(map(repr, ALL_SCENARIOS))}") from None


def fingertip_m(scenario: str, t_s: ArrayLike) -> FloatArray:
    """Vectorised ground truth: fingertip of ``scenario`` at times ``t_s`` (s) → (N, 3) optical frame (m)."""
    return get_scenario(scenario).tip_m(t_s)


#: The default (thesis) axis map, Δp_robot = M · Δp_camera (section 4.1.1).
THESIS_AXIS_MAP: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))


def reference_m(scenario: str, t_s: ArrayLike, tcp_start_m: ArrayLike,
                axis_map: ArrayLike = THESIS_AXIS_MAP) -> FloatArray:
    """The reference TCP trajectory a perfect follower would trace: ``tcp_start + M · (tip(t) − tip(0))``.

    Args:
        scenario: scenario name.
        t_s: times (s), scalar or (N,).
        tcp_start_m: the robot's start TCP position (3,), robot base frame (m).
        axis_map: 3×3 camera → robot rotation M (default: the thesis map).

    Returns:
        (N, 3) positions in the robot base frame (m). For a five-finger scenario, ``tip(0)`` is the first tip in view
        among ``t_s`` (as ``follow record`` takes its first frame in view) and rows with no hand in view are NaN.
    """
    sc = get_scenario(scenario)
    m = np.asarray(axis_map, dtype=np.float64).reshape(3, 3)
    tips = sc.tip_m(t_s)
    if sc.person is None:
        delta = tips - sc.tip_m(0.0)
    else:
        seen = np.flatnonzero(np.all(np.isfinite(tips), axis=1))
        delta = tips - (tips[seen[0]] if seen.size else np.nan)
    out: FloatArray = np.asarray(tcp_start_m, dtype=np.float64).reshape(1, 3) + delta @ m.T
    return out
