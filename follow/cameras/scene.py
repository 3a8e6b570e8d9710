"""The synthetic camera's analytic scene and its vectorised ray-cast depth renderer.

Everything is in the camera optical frame (x right, y down, z forward; metres); the camera sits at the origin.
The ray of pixel (u, v) is ``d = (sx, sy, 1)`` with ``sx = (u − cx)/fx``, ``sy = (v − cy)/fy``, so a hit at ray
parameter ``t`` lies at ``t·d`` and its depth (what a Kinect reports) is ``z = t``.

The scene: a wall (a plane ~2.8 m away, turned 4° about the vertical), the floor 1.15 m below the camera, a desk
(top 0.42 m below the camera, 1.22–1.56 m away) with a monitor on it, a cabinet, and a person standing behind the desk
(torso, shoulders, head, neck, legs, a hanging left arm). Those are static and rendered once per intrinsics (cached).
The right arm reaches over the desk towards the camera and moves rigidly with the fingertip: the index finger
(a capsule pointing at the camera, ~9° off its line of sight), the palm and the curled fingers (rotated ellipsoids),
the thumb and the forearm (capsules). The upper arm is a capsule from the fixed shoulder to the moving elbow.

**True fingertip**: the surface point at the end of the index finger along its axis, i.e. the apex of the capsule's
end cap, ``tip = end_centre + radius · axis``. Because the finger points roughly at the camera, the nearest valid pixel
of a clean render lies within 5 mm of it over every scenario (the nearest point of a tilted cap lies slightly off the
apex, and pixels sample the surface ~3 mm apart at 1 m); every other surface of the person, the desk and the room is
farther from the camera.

About 59k of the 217k pixels fall inside the thesis' depth crop (0.5–1.85 m), like the 55–60k points the thesis
reports after cropping. Each frame, only the moving primitives are ray-cast, each restricted to its image-space
bounding box.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from follow.frames import CameraInfo, Float32Array, FloatArray, pixel_rays

_INF = np.float32(np.inf)

Vec3 = tuple[float, float, float]
Rot3 = tuple[Vec3, Vec3, Vec3]

#: Index finger: radius (m) and length between its end-cap centres (m).
FINGER_RADIUS_M = 0.0085
FINGER_LENGTH_M = 0.072
#: Direction the index finger points (knuckle → tip), unit, optical frame: towards the camera, tilted left and up.
FINGER_AXIS = tuple(float(c) for c in np.array([-0.12, -0.10, -1.0]) / np.linalg.norm([-0.12, -0.10, -1.0]))
#: Fixed right shoulder (m); the upper arm joins it to the moving elbow.
SHOULDER_M = (0.18, 0.05, 1.70)
#: Wall: points p with n·p = offset (n unit, m).
WALL_NORMAL = (math.sin(math.radians(4.0)), 0.0, math.cos(math.radians(4.0)))
WALL_OFFSET_M = 2.8
#: Floor: the plane y = FLOOR_Y_M (camera 1.15 m above it).
FLOOR_Y_M = 1.15


def _vec(p: ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(p, dtype=np.float64).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


def _unit(p: ArrayLike) -> FloatArray:
    a = np.asarray(p, dtype=np.float64).reshape(3)
    return a / float(np.linalg.norm(a))


class Primitive(Protocol):
    """A closed analytic surface the renderer can ray-cast."""

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """Depth (m) of the first hit of the rays ``(sx, sy, 1)`` from the origin; +inf where they miss."""
        ...

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """Axis-aligned bounds (lo, hi) in metres, or None when unbounded (planes)."""
        ...


def _first_root(a: NDArray[np.floating[Any]], b: NDArray[np.floating[Any]], c: float) -> Float32Array:
    """Smaller positive root of ``a t² − 2 b t + c = 0`` (+inf when none), in a cancellation-free form."""
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        # (b − √disc)/a rewritten as c/(b + √disc): stable when √disc ≈ b.
        t = np.where(b > 0, c / (b + root), (b - root) / a)
    ok = (disc >= 0) & (t > 0) & (a > 1e-12)
    return np.where(ok, t, _INF).astype(np.float32, copy=False)


@dataclass(frozen=True)
class Plane:
    """The plane ``normal · p = offset_m`` (normal unit)."""

    normal: tuple[float, float, float]
    offset_m: float

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """See :class:`Primitive`."""
        nx, ny, nz = self.normal
        den = sx * nx + sy * ny + nz
        with np.errstate(divide="ignore", invalid="ignore"):
            t = self.offset_m / den
        return np.where(t > 0, t, _INF).astype(np.float32, copy=False)

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """See :class:`Primitive`."""
        return None


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lo_m ≤ p ≤ hi_m`` (m)."""

    lo_m: tuple[float, float, float]
    hi_m: tuple[float, float, float]

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """See :class:`Primitive` (slab method; the origin is outside the box)."""
        t_near = np.full(sx.shape, float(self.lo_m[2]), dtype=np.float32)
        t_far = np.full(sx.shape, float(self.hi_m[2]), dtype=np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            for s, lo, hi in ((sx, self.lo_m[0], self.hi_m[0]), (sy, self.lo_m[1], self.hi_m[1])):
                t1, t2 = lo / s, hi / s
                inside = (lo <= 0.0) & (hi >= 0.0)
                near = np.where(s == 0, np.where(inside, -_INF, _INF), np.minimum(t1, t2))
                far = np.where(s == 0, np.where(inside, _INF, -_INF), np.maximum(t1, t2))
                t_near = np.maximum(t_near, near)
                t_far = np.minimum(t_far, far)
        return np.where((t_near <= t_far) & (t_near > 0), t_near, _INF).astype(np.float32, copy=False)

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """See :class:`Primitive`."""
        return np.array(self.lo_m), np.array(self.hi_m)


@dataclass(frozen=True)
class Sphere:
    """A sphere (m)."""

    centre_m: tuple[float, float, float]
    radius_m: float

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """See :class:`Primitive`."""
        cx, cy, cz = self.centre_m
        a = sx * sx + sy * sy + 1.0
        b = sx * cx + sy * cy + cz
        return _first_root(a, b, cx * cx + cy * cy + cz * cz - self.radius_m**2)

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """See :class:`Primitive`."""
        c = np.array(self.centre_m)
        return c - self.radius_m, c + self.radius_m


@dataclass(frozen=True)
class Capsule:
    """All points within ``radius_m`` of the segment ``a_m``–``b_m`` (m)."""

    a_m: tuple[float, float, float]
    b_m: tuple[float, float, float]
    radius_m: float

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """See :class:`Primitive`: the first hit of a union is the least of its parts' first hits."""
        a = np.array(self.a_m)
        axis = np.array(self.b_m) - a
        length_m = float(np.linalg.norm(axis))
        ux, uy, uz = (float(c) for c in axis / length_m)
        ax, ay, az = self.a_m
        au = ax * ux + ay * uy + az * uz
        du = sx * ux + sy * uy + uz
        dd = sx * sx + sy * sy + 1.0
        # Infinite cylinder about the axis, kept where the hit projects onto the segment.
        qa = dd - du * du
        qb = (sx * ax + sy * ay + az) - du * au
        t_cyl = _first_root(qa, qb, ax * ax + ay * ay + az * az - au * au - self.radius_m**2)
        s = t_cyl * du - au
        t_cyl = np.where((s >= 0) & (s <= length_m), t_cyl, _INF)
        t_a = Sphere(self.a_m, self.radius_m).hit_z(sx, sy)
        t_b = Sphere(self.b_m, self.radius_m).hit_z(sx, sy)
        return np.minimum(np.minimum(t_cyl, t_a), t_b)

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """See :class:`Primitive`."""
        ends = np.array([self.a_m, self.b_m])
        return ends.min(axis=0) - self.radius_m, ends.max(axis=0) + self.radius_m


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid: centre (m), orientation (``rotation``'s columns: its axes in the optical frame), semi-axes (m)."""

    centre_m: tuple[float, float, float]
    rotation: Rot3
    semi_axes_m: tuple[float, float, float]

    def hit_z(self, sx: Float32Array, sy: Float32Array) -> Float32Array:
        """See :class:`Primitive`: in the ellipsoid's scaled frame it is the unit sphere."""
        r = np.array(self.rotation)
        e = np.array(self.semi_axes_m)
        c_local = (r.T @ np.array(self.centre_m)) / e
        d_local = [(sx * float(r[0, i]) + sy * float(r[1, i]) + float(r[2, i])) * float(1.0 / e[i]) for i in range(3)]
        a = d_local[0] * d_local[0] + d_local[1] * d_local[1] + d_local[2] * d_local[2]
        b = d_local[0] * float(c_local[0]) + d_local[1] * float(c_local[1]) + d_local[2] * float(c_local[2])
        return _first_root(a, b, float(c_local @ c_local) - 1.0)

    def aabb_m(self) -> tuple[FloatArray, FloatArray] | None:
        """See :class:`Primitive`."""
        r = np.array(self.rotation)
        ext = np.sqrt(((r * np.array(self.semi_axes_m)) ** 2).sum(axis=1))
        c = np.array(self.centre_m)
        return c - ext, c + ext


def _frame(forward: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A right-handed hand frame: ``side``, ``down`` (towards +y, ⟂ forward) and ``forward``."""
    side = _unit(np.cross(forward, (0.0, 1.0, 0.0)))
    down = np.cross(forward, side)
    if down[1] < 0:
        side, down = -side, -down
    return side, down, forward


def _rotation(side: FloatArray, down: FloatArray, forward: FloatArray) -> Rot3:
    m = np.column_stack((side, down, forward))
    return (_vec(m[0]), _vec(m[1]), _vec(m[2]))


def static_primitives() -> list[Primitive]:
    """The room, the desk and the still parts of the person."""
    prims: list[Primitive] = [
        Plane(WALL_NORMAL, WALL_OFFSET_M),
        Plane((0.0, 1.0, 0.0), FLOOR_Y_M),
        # Desk top, two front legs, a monitor standing on it.
        Box((-0.65, 0.42, 1.22), (0.75, 0.45, 1.56)),
        Box((-0.65, 0.45, 1.22), (-0.61, FLOOR_Y_M, 1.26)),
        Box((0.71, 0.45, 1.22), (0.75, FLOOR_Y_M, 1.26)),
        Box((-0.60, 0.08, 1.40), (-0.26, 0.42, 1.44)),
        # A cabinet to the right, behind the desk.
        Box((0.60, -0.45, 1.60), (0.95, 0.42, 1.90)),
        # The person behind the desk.
        Ellipsoid((0.03, 0.36, 1.73), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.21, 0.36, 0.13)),
        Ellipsoid((0.03, 0.08, 1.73), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.23, 0.07, 0.11)),
        Capsule((0.03, -0.08, 1.74), (0.03, 0.02, 1.74), 0.05),
        Sphere((0.03, -0.19, 1.74), 0.10),
        Capsule((-0.18, 0.09, 1.73), (-0.22, 0.56, 1.71), 0.045),
        Capsule((-0.06, 0.62, 1.74), (-0.08, FLOOR_Y_M - 0.05, 1.74), 0.07),
        Capsule((0.12, 0.62, 1.74), (0.14, FLOOR_Y_M - 0.05, 1.74), 0.07),
    ]
    return prims


def moving_primitives(tip_m: ArrayLike) -> list[Primitive]:
    """The right hand, forearm and upper arm for a true fingertip at ``tip_m`` (optical frame, m).

    The hand and forearm are rigid and translate with the tip; the upper arm joins the elbow to the fixed shoulder.
    """
    tip = np.asarray(tip_m, dtype=np.float64).reshape(3)
    fwd = np.array(FINGER_AXIS)
    side, down, _ = _frame(fwd)
    rot = _rotation(side, down, fwd)
    end = tip - FINGER_RADIUS_M * fwd
    knuckle = end - FINGER_LENGTH_M * fwd
    palm = knuckle - 0.048 * fwd + 0.018 * down
    curled = knuckle - 0.006 * fwd + 0.030 * down + 0.004 * side
    thumb_base = palm - 0.01 * fwd + 0.035 * side
    thumb_tip = knuckle + 0.028 * side + 0.012 * down - 0.01 * fwd
    wrist = palm - 0.045 * fwd
    elbow = wrist + 0.26 * _unit((0.30, 0.25, 1.0))
    return [
        Capsule(_vec(knuckle), _vec(end), FINGER_RADIUS_M),
        Ellipsoid(_vec(palm), rot, (0.042, 0.024, 0.052)),
        Ellipsoid(_vec(curled), rot, (0.036, 0.018, 0.024)),
        Capsule(_vec(thumb_base), _vec(thumb_tip), 0.0095),
        Capsule(_vec(wrist), _vec(elbow), 0.032),
        Capsule(_vec(elbow), SHOULDER_M, 0.045),
    ]


def pixel_bbox(prim: Primitive, info: CameraInfo) -> tuple[int, int, int, int] | None:
    """Pixel window ``(v0, v1, u0, u1)`` (half-open) holding every pixel centre whose ray may hit ``prim``.

    None when it is entirely outside the image; the whole image when unbounded or reaching behind the camera.
    """
    box = prim.aabb_m()
    if box is None or box[0][2] <= 1e-3:
        return 0, info.height, 0, info.width
    lo, hi = box
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    u = corners[:, 0] / corners[:, 2] * info.fx + info.cx
    v = corners[:, 1] / corners[:, 2] * info.fy + info.cy
    u0, u1 = max(0, math.floor(u.min())), min(info.width, math.ceil(u.max()) + 1)
    v0, v1 = max(0, math.floor(v.min())), min(info.height, math.ceil(v.max()) + 1)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


@functools.lru_cache(maxsize=8)
def rays(info: CameraInfo) -> tuple[Float32Array, Float32Array]:
    """Cached per-pixel ray slopes (read-only (H, W) float32)."""
    sx, sy = pixel_rays(info)
    sx.flags.writeable = False
    sy.flags.writeable = False
    return sx, sy


def composite_min_m(depth: Float32Array, prims: Sequence[Primitive], info: CameraInfo, restrict: bool) -> None:
    """Lower ``depth`` (m, (H, W) float32, in place) to each primitive's first hit; ``restrict`` ray-casts each one
    only inside its :func:`pixel_bbox` (the same image, faster)."""
    sx, sy = rays(info)
    for prim in prims:
        window = pixel_bbox(prim, info) if restrict else (0, info.height, 0, info.width)
        if window is None:
            continue
        v0, v1, u0, u1 = window
        view = depth[v0:v1, u0:u1]
        np.minimum(view, prim.hit_z(sx[v0:v1, u0:u1], sy[v0:v1, u0:u1]), out=view)


@functools.lru_cache(maxsize=8)
def static_depth_m(info: CameraInfo) -> Float32Array:
    """Cached clean depth (m, +inf where nothing) of the static scene (read-only (H, W) float32)."""
    depth = np.full((info.height, info.width), _INF, dtype=np.float32)
    composite_min_m(depth, static_primitives(), info, restrict=False)
    depth.flags.writeable = False
    return depth


def render_depth_m(tip_m: ArrayLike, info: CameraInfo, *, restrict: bool = True) -> Float32Array:
    """Clean depth image (m, +inf where no surface) of the scene with the fingertip at ``tip_m`` (optical frame, m).

    ``restrict=False`` ray-casts the moving parts over the whole image (the slow reference the bench compares with).
    """
    depth = static_depth_m(info).copy()
    composite_min_m(depth, moving_primitives(tip_m), info, restrict)
    return depth
