"""A person with a five-finger hand for the synthetic camera: the hand model, the body, and the room with a chair.

Everything is in the camera optical frame (x right, y down, z forward; metres), like :mod:`follow.cameras.scene`.

**The hand** is rigid in its own frame, whose axes (the columns of a pose's rotation) are ``a`` (across the palm,
towards the thumb), ``u`` (up the palm, wrist → knuckles) and ``n = a × u`` (out of the palm's inner face). Two
shapes:

- ``open``: five spread fingers, each one capsule (radius 8–9.5 mm; 60–82 mm from knuckle to tip; adjacent
  fingertips 30–40 mm apart, the thumb spread wide), flexed 10–18° towards the palm's side, on an ellipsoidal palm
  80 mm wide, 90 mm long and 26 mm thick. The tip to follow is the middle finger's.
- ``point``: the index finger straight along ``u``, the other three curled against the palm (short capsules), the
  thumb folded over them. The tip to follow is the index finger's.

A fingertip is the surface point at the end of its finger along the finger's axis: the apex of the capsule's end
cap, ``end_centre + radius · axis`` (the same definition as the single-finger scene's).

**The body** stands facing the camera: torso, shoulders, neck, head, legs, a hanging left arm; the right arm's upper
arm and forearm join the shoulder to the hand's wrist through an elbow placed by two-link inverse kinematics.

**The room** (:func:`room_primitives`): the wall and floor of :mod:`follow.cameras.scene` and a chair near the
image's right border whose back (front face 1.46 m away) lies inside the thesis' 0.5–1.85 m depth crop; nothing else
of the empty room does. It is rendered once per intrinsics (cached); a body standing still is cached too (a few
poses), so a frame ray-casts only the hand and arm, each primitive restricted to its image-space bounding box.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from follow.cameras.scene import (
    FLOOR_Y_M,
    WALL_NORMAL,
    WALL_OFFSET_M,
    Box,
    Capsule,
    Ellipsoid,
    Plane,
    Primitive,
    Rot3,
    Sphere,
    composite_min_m,
    rays,
)
from follow.frames import CameraInfo, Float32Array, FloatArray

HandShape = Literal["open", "point"]

#: Finger names, in the order every fingertip array uses.
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class Finger:
    """One straight finger in the hand frame: knuckle (m), unit axis, knuckle → end-cap-centre length (m), radius."""

    base_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    length_m: float
    radius_m: float

    def tip_local_m(self) -> FloatArray:
        """The fingertip (apex of the end cap along the axis) in the hand frame (m)."""
        out: FloatArray = np.asarray(self.base_m) + (self.length_m + self.radius_m) * np.asarray(self.axis)
        return out

    def end_local_m(self) -> FloatArray:
        """Centre of the end cap in the hand frame (m)."""
        out: FloatArray = np.asarray(self.base_m) + self.length_m * np.asarray(self.axis)
        return out


def _axis(spread_deg: float, flex_deg: float) -> tuple[float, float, float]:
    """Unit finger axis in the hand frame: turned ``spread_deg`` from ``u`` towards ``a``, ``flex_deg`` towards ``n``."""
    s, f = math.radians(spread_deg), math.radians(flex_deg)
    return (math.sin(s) * math.cos(f), math.cos(s) * math.cos(f), math.sin(f))


def _toward(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[tuple[float, float, float], float]:
    d = np.subtract(b, a)
    length = float(np.linalg.norm(d))
    unit = d / length
    return (float(unit[0]), float(unit[1]), float(unit[2])), length


def _curled(base: tuple[float, float, float], end: tuple[float, float, float], radius_m: float) -> Finger:
    axis, length = _toward(base, end)
    return Finger(base, axis, length, radius_m)


#: The open hand's fingers (thumb, index, middle, ring, little), hand frame (m).
OPEN_FINGERS: tuple[Finger, ...] = (
    Finger((0.030, -0.012, 0.0), _axis(52.0, 10.0), 0.054, 0.0095),
    Finger((0.026, 0.042, 0.0), _axis(11.0, 14.0), 0.066, 0.0085),
    Finger((0.007, 0.045, 0.0), _axis(0.0, 18.0), 0.073, 0.0088),
    Finger((-0.012, 0.042, 0.0), _axis(-10.0, 14.0), 0.067, 0.0084),
    Finger((-0.029, 0.034, 0.0), _axis(-22.0, 12.0), 0.052, 0.0080),
)
#: The pointing hand's fingers: index straight along ``u``, the others curled onto the palm, hand frame (m).
POINT_FINGERS: tuple[Finger, ...] = (
    _curled((0.030, -0.010, 0.012), (0.006, 0.030, 0.034), 0.0095),
    Finger((0.024, 0.042, 0.0), (0.0, 1.0, 0.0), 0.066, 0.0085),
    _curled((0.006, 0.044, 0.004), (0.004, 0.018, 0.034), 0.0088),
    _curled((-0.012, 0.041, 0.004), (-0.011, 0.016, 0.032), 0.0084),
    _curled((-0.029, 0.034, 0.004), (-0.027, 0.014, 0.028), 0.0080),
)
#: Which finger's tip is the one to follow, per shape (index into :data:`FINGERS`).
FOLLOWED: dict[HandShape, int] = {"open": 2, "point": 1}
#: Palm: an ellipsoid at the hand frame's origin with these semi-axes along a, u, n (m).
PALM_SEMI_AXES_M = (0.040, 0.046, 0.013)
#: The wrist in the hand frame (m): where the forearm starts.
WRIST_LOCAL_M = (0.0, -0.050, -0.004)
#: Right arm: upper arm and forearm lengths (m).
UPPER_ARM_M = 0.29
FOREARM_M = 0.27
#: Standing body: the torso centre's height as y in the optical frame (camera 1.15 m above the floor), m.
TORSO_Y_M = 0.0


def fingers_of(shape: HandShape) -> tuple[Finger, ...]:
    """The five fingers of ``shape`` (thumb … little)."""
    return OPEN_FINGERS if shape == "open" else POINT_FINGERS


def tips_local_m(shape: HandShape) -> FloatArray:
    """(5, 3) fingertips of ``shape`` in the hand frame (m), thumb … little."""
    return np.array([f.tip_local_m() for f in fingers_of(shape)])


def tips_m(shape: HandShape, palm_m: ArrayLike, rotation: ArrayLike) -> FloatArray:
    """Fingertips of hands at ``palm_m`` (N, 3) m turned by ``rotation`` (N, 3, 3) → (N, 5, 3) optical frame (m)."""
    palm = np.asarray(palm_m, dtype=np.float64).reshape(-1, 3)
    rot = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
    out: FloatArray = palm[:, None, :] + np.einsum("nij,kj->nki", rot, tips_local_m(shape))
    return out


@dataclass(frozen=True)
class HandPose:
    """A hand in the camera frame: its shape, palm centre (m) and rotation (columns a, u, n in the optical frame)."""

    shape: HandShape
    palm_m: tuple[float, float, float]
    rotation: Rot3

    def _r(self) -> FloatArray:
        return np.asarray(self.rotation, dtype=np.float64)

    def to_camera_m(self, local_m: ArrayLike) -> FloatArray:
        """A hand-frame point (m) in the optical frame (m)."""
        out: FloatArray = np.asarray(self.palm_m) + self._r() @ np.asarray(local_m, dtype=np.float64)
        return out

    def fingertips_m(self) -> FloatArray:
        """(5, 3) fingertips (thumb … little), optical frame (m)."""
        out: FloatArray = tips_m(self.shape, self.palm_m, self._r())[0]
        return out

    def followed_tip_m(self) -> FloatArray:
        """The tip to follow (m): the middle finger's for ``open``, the index finger's for ``point``."""
        out: FloatArray = self.fingertips_m()[FOLLOWED[self.shape]]
        return out

    def wrist_m(self) -> FloatArray:
        """Where the forearm meets the hand (m)."""
        return self.to_camera_m(WRIST_LOCAL_M)

    def finger_primitives(self) -> list[Capsule]:
        """The five finger capsules (thumb … little)."""
        return [Capsule(_v(self.to_camera_m(f.base_m)), _v(self.to_camera_m(f.end_local_m())), f.radius_m)
                for f in fingers_of(self.shape)]

    def primitives(self) -> list[Primitive]:
        """Fingers and palm."""
        prims: list[Primitive] = list(self.finger_primitives())
        prims.append(Ellipsoid(_v(self.palm_m), self.rotation, PALM_SEMI_AXES_M))
        return prims


@dataclass(frozen=True)
class BodyPose:
    """A person standing facing the camera: the torso's centre (x, z) in metres (its height is fixed)."""

    x_m: float
    z_m: float

    def right_shoulder_m(self) -> FloatArray:
        """The right shoulder joint (m): on the image's left (−x) of the torso, the person facing the camera."""
        return np.array([self.x_m - 0.19, TORSO_Y_M - 0.21, self.z_m])

    def primitives(self) -> list[Primitive]:
        """Torso, shoulders, neck, head, legs and the hanging left arm."""
        x, y, z = self.x_m, TORSO_Y_M, self.z_m
        eye: Rot3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        return [
            Ellipsoid((x, y + 0.02, z), eye, (0.18, 0.27, 0.11)),
            Ellipsoid((x, y - 0.20, z), eye, (0.21, 0.06, 0.10)),
            Capsule((x, y - 0.32, z), (x, y - 0.24, z), 0.05),
            Sphere((x, y - 0.44, z + 0.01), 0.095),
            Capsule((x - 0.09, y + 0.28, z), (x - 0.10, FLOOR_Y_M - 0.05, z), 0.07),
            Capsule((x + 0.09, y + 0.28, z), (x + 0.10, FLOOR_Y_M - 0.05, z), 0.07),
            Capsule((x + 0.20, y - 0.19, z), (x + 0.23, y + 0.50, z + 0.01), 0.042),
        ]


def _v(p: ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(p, dtype=np.float64).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


def elbow_m(shoulder_m: ArrayLike, wrist_m: ArrayLike) -> FloatArray:
    """The elbow (m) of a two-link arm (:data:`UPPER_ARM_M`, :data:`FOREARM_M`) from the shoulder to the wrist,
    bent outwards (−x) and down; the arm is stretched straight when the wrist is out of reach."""
    s = np.asarray(shoulder_m, dtype=np.float64)
    w = np.asarray(wrist_m, dtype=np.float64)
    d = w - s
    dist = float(np.linalg.norm(d))
    along = d / dist
    reach = min(dist, UPPER_ARM_M + FOREARM_M - 1e-6)
    # Distance from the shoulder to the elbow's foot on the shoulder–wrist line, and the elbow's offset from it.
    foot = (UPPER_ARM_M**2 - FOREARM_M**2 + reach**2) / (2.0 * reach)
    height = math.sqrt(max(UPPER_ARM_M**2 - foot**2, 0.0))
    pole = np.array([-0.5, 1.0, 0.25]) - along * float(np.dot(np.array([-0.5, 1.0, 0.25]), along))
    norm = float(np.linalg.norm(pole))
    perp = pole / norm if norm > 1e-9 else np.array([0.0, 1.0, 0.0])
    out: FloatArray = s + foot * along + height * perp
    return out


def arm_primitives(body: BodyPose, hand: HandPose) -> list[Primitive]:
    """The right upper arm and forearm joining ``body``'s shoulder to ``hand``'s wrist."""
    shoulder = body.right_shoulder_m()
    wrist = hand.wrist_m()
    elbow = elbow_m(shoulder, wrist)
    return [Capsule(_v(wrist), _v(elbow), 0.030), Capsule(_v(elbow), _v(shoulder), 0.042)]


#: The chair's back (m): its front face, 1.46 m away, is inside the 0.5–1.85 m crop, near the image's right border.
CHAIR_BACK_LO_M = (0.55, 0.28, 1.46)
CHAIR_BACK_HI_M = (0.95, 0.68, 1.50)


def room_primitives() -> list[Primitive]:
    """The empty room: wall, floor and a chair (back, seat, four legs)."""
    x0, x1 = CHAIR_BACK_LO_M[0], CHAIR_BACK_HI_M[0]
    seat_y, z0, z1 = 0.68, CHAIR_BACK_HI_M[2], 1.90
    legs = [Box((x, seat_y + 0.04, z), (x + 0.03, FLOOR_Y_M, z + 0.03))
            for x in (x0, x1 - 0.03) for z in (z0, z1 - 0.03)]
    return [
        Plane(WALL_NORMAL, WALL_OFFSET_M),
        Plane((0.0, 1.0, 0.0), FLOOR_Y_M),
        Box(CHAIR_BACK_LO_M, CHAIR_BACK_HI_M),
        Box((x0, seat_y, z0), (x1, seat_y + 0.04, z1)),
        *legs,
    ]


@dataclass(frozen=True)
class SceneState:
    """What the camera sees at one instant: the person's body and right hand, each absent when None."""

    body: BodyPose | None
    hand: HandPose | None

    def moving_primitives(self) -> list[Primitive]:
        """The hand, and the right arm when there is a body to hang it on."""
        if self.hand is None:
            return []
        prims = self.hand.primitives()
        if self.body is not None:
            prims.extend(arm_primitives(self.body, self.hand))
        return prims


def _readonly(a: Float32Array) -> Float32Array:
    a.flags.writeable = False
    return a


@functools.lru_cache(maxsize=8)
def room_depth_m(info: CameraInfo) -> Float32Array:
    """Cached clean depth (m, +inf where nothing) of the empty room (read-only (H, W) float32)."""
    depth = np.full((info.height, info.width), np.inf, dtype=np.float32)
    composite_min_m(depth, room_primitives(), info, restrict=False)
    return _readonly(depth)


@functools.lru_cache(maxsize=8)
def body_depth_m(info: CameraInfo, body: BodyPose | None) -> Float32Array:
    """Cached clean depth (m) of the room with ``body`` standing in it (read-only (H, W) float32)."""
    if body is None:
        return room_depth_m(info)
    depth = room_depth_m(info).copy()
    composite_min_m(depth, body.primitives(), info, restrict=True)
    return _readonly(depth)


def render_state_depth_m(state: SceneState, info: CameraInfo, *, restrict: bool = True) -> Float32Array:
    """Clean depth image (m, +inf where no surface) of ``state``: the room, the body, the arm and the hand.

    ``restrict=False`` ray-casts the hand and arm over the whole image (the slow reference).
    """
    depth = body_depth_m(info, state.body).copy()
    composite_min_m(depth, state.moving_primitives(), info, restrict)
    return depth


def nearest_point_m(depth_m: Float32Array, info: CameraInfo) -> FloatArray:
    """The 3-D point (m) of the nearest (least depth) finite pixel of a clean depth image."""
    v, u = np.unravel_index(int(np.argmin(depth_m)), depth_m.shape)
    sx, sy = rays(info)
    z = float(depth_m[v, u])
    return np.array([float(sx[v, u]) * z, float(sy[v, u]) * z, z])
