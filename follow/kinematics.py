"""Universal Robots arm kinematics from DH tables: FK, closed-form IK (all 8 branches), geometric Jacobian.

Frames. Every pose here is in the **controller's base frame** — the frame the teach pendant shows and RTDE reports
as ``actual_TCP_pose`` — and the tool frame is the flange (``tool0``, no TCP offset). A ROS URDF ``base_link``
(ur_description) is this frame turned 180° about z: ``T_baselink_tool = Rz(π) · T_base_tool``, i.e. x and y flip
sign and z is unchanged (:func:`base_to_ros_base_link`).

DH convention (standard, as UR publishes it): ``A_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)``, ``T_base_tool =
A_1 ⋯ A_6``. All six models share α = (90°, 0, 0, 90°, −90°, 0), a₁ = d₂ = d₃ = a₄ = a₅ = a₆ = 0, which is what
the closed-form IK relies on (three parallel middle axes, non-spherical wrist: up to 8 solutions).

Who computes what (``bench/planning.py`` measures each against its alternatives in one run):

- :meth:`URModel.fk` and :meth:`URModel.jacobian` run on **pinocchio**: a pinocchio model built from the same DH
  table (:meth:`URModel.to_pinocchio`), ``forwardKinematics`` + ``updateFramePlacement`` for the flange pose and
  ``computeFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` for the Jacobian (base-frame linear velocity of the flange
  origin and base-frame angular velocity — the convention of the DH kernels). Both agree with the kernels within
  1e-15 but not bit for bit (another order of operations). From Python a call takes about 1.2 µs, against about
  4.1 µs (FK) and 4.6 µs (Jacobian) for our numba kernels.
- The closed-form IK (all 8 branches, joint limits, nearest branch) and the condition number are our numba kernels
  (``cache=True``: compiled once per machine, then loaded); pinocchio has no closed-form IK for this arm.
- The numba FK and Jacobian kernels (``_fk_kernel``, ``_jacobian_kernel``; :func:`fk_numba`, :func:`jacobian_numba`
  from Python) are what compiled code calls: the safety envelope's cycle (:mod:`follow.safety_kernels`), the lead
  guard and the servo planner's speed limits, where a call into pinocchio is not possible. From Python, pinocchio
  stays the faster call; the tests hold the two to each other (1e-12).

Concurrency. The module's models (:data:`UR5`, …) are shared by the perception and control threads and copied into
spawned processes. The pinocchio ``Model`` is read-only and shared; a pinocchio ``Data`` is mutable scratch, so no
two calls that overlap in time may use the same one. Each URModel keeps a pool of ``Data`` in a
``collections.deque``: a call pops one (or creates one when the pool is empty), computes, and appends it back.
``deque.append``/``deque.pop`` are documented as thread-safe, so concurrent calls — in threads, or interleaved by
anything else — each hold their own ``Data``, and the pool grows to the largest number of calls ever in flight at
once (a few). This is re-entrancy by ordinary data structures, not thread handling: the module starts, names and
tracks no threads, which is why it can stay in the pure layer (``threading.local`` would put a thread primitive in
it; a ``ContextVar`` would not be safe, because ``asyncio.to_thread`` runs a copy of the caller's context — the same
objects — in another thread). The pinocchio objects are built on a model's first FK or Jacobian call and are never
pickled: a URModel pickles as its DH table and limits (:meth:`URModel.__reduce__`) and rebuilds them lazily in
the process that unpickles it.

:func:`warm_up` loads the numba kernels and builds the pinocchio objects eagerly, so that neither JIT nor set-up
time lands in a latency figure.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any

import numba
import numpy as np
import pinocchio as pin

from follow.errors import ConfigError
from follow.frames import FloatArray

TWO_PI = 2.0 * math.pi
_ALPHA_UR = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
# The three singularities of the closed form (each needs its own care, see _ik_kernel):
_SING_S5 = 1e-10  # |sin q5| below this is the wrist singularity: q6 is free and taken from the hint
_SING_SHOULDER = 1e-14  # d4/r within this of 1 is the shoulder singularity: both q1 branches meet (FK of an
#                          exactly singular q gives d4/r − 1 ≤ 1.1e-15 on every model)
_TOL_ELBOW = 1e-10  # cos q3 beyond ±1 by less than this is the straight (or folded) elbow, not out of reach


# ---------------------------------------------------------------- kernels (numba)
@numba.njit(cache=True)
def _chain_link(T: FloatArray, theta: float, d: float, a: float, alpha: float) -> None:  # pragma: no cover
    """``T ← T · A`` in place, ``A = Rz(θ) Tz(d) Tx(a) Rx(α)`` written out: no temporary and no
    BLAS call, so the kernels that chain six links cost well under a microsecond inside compiled code."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    for r in range(3):
        t0, t1, t2 = T[r, 0], T[r, 1], T[r, 2]
        T[r, 0] = t0 * ct + t1 * st
        T[r, 1] = (t1 * ct - t0 * st) * ca + t2 * sa
        T[r, 2] = (t0 * st - t1 * ct) * sa + t2 * ca
        T[r, 3] = T[r, 3] + (t0 * ct + t1 * st) * a + t2 * d


@numba.njit(cache=True)
def _fk_kernel(d: FloatArray, a: FloatArray, alpha: FloatArray, q: FloatArray) -> FloatArray:  # pragma: no cover
    T = np.eye(4)
    for i in range(6):
        _chain_link(T, q[i], d[i], a[i], alpha[i])
    return T


@numba.njit(cache=True)
def _jacobian_kernel(d: FloatArray, a: FloatArray, alpha: FloatArray, q: FloatArray) -> FloatArray:  # pragma: no cover
    origins = np.zeros((7, 3))
    axes = np.zeros((7, 3))
    T = np.eye(4)
    axes[0, 2] = 1.0
    for i in range(6):
        _chain_link(T, q[i], d[i], a[i], alpha[i])
        origins[i + 1] = T[:3, 3]
        axes[i + 1] = T[:3, 2]
    J = np.zeros((6, 6))
    p = origins[6]
    for i in range(6):
        z = axes[i]
        r = p - origins[i]
        J[0, i] = z[1] * r[2] - z[2] * r[1]
        J[1, i] = z[2] * r[0] - z[0] * r[2]
        J[2, i] = z[0] * r[1] - z[1] * r[0]
        J[3, i] = z[0]
        J[4, i] = z[1]
        J[5, i] = z[2]
    return J


@numba.njit(cache=True)
def _wrap(x: float) -> float:  # pragma: no cover
    """Angle into (−π, π]."""
    y = x - TWO_PI * math.floor((x + math.pi) / TWO_PI)
    return math.pi if y <= -math.pi else y


@numba.njit(cache=True)
def _clamp_unit(x: float, tol: float) -> float:  # pragma: no cover
    """Clamp into [−1, 1] when within ``tol`` of it; NaN marks 'no solution'."""
    if x > 1.0:
        return 1.0 if x <= 1.0 + tol else math.nan
    if x < -1.0:
        return -1.0 if x >= -1.0 - tol else math.nan
    return x


@numba.njit(cache=True)
def _snap_unit(x: float, tol: float) -> float:  # pragma: no cover
    """±1 when within ``tol`` of ±1 on either side, NaN beyond ±(1 + tol), else ``x``."""
    y = _clamp_unit(x, tol)
    if abs(y) >= 1.0 - tol:
        return math.copysign(1.0, y)
    return y


@numba.njit(cache=True)
def _ik_kernel(d: FloatArray, a: FloatArray, T: FloatArray,
               q6_hint: float) -> tuple[FloatArray, np.ndarray]:  # pragma: no cover
    """All 8 branches; row k is valid where ``ok[k]``. Angles in (−π, π]; ``q6_hint`` (rad) is q6 at the wrist
    singularity.

    The singular poses, where a textbook closed form loses the answer to roundoff:

    - shoulder (the wrist point o5 in the plane of axes 1 and 2, r = d4): both q1 branches meet, and asin near 1
      turns a roundoff ε in d4/r into √ε in q1 (≈ 3e-8 rad), enough to tilt a singular wrist off its singularity;
      d4/r within ``_SING_SHOULDER`` of 1 is snapped to 1, which moves the pose by d4·1e-14 m and q1 by
      √(2e-14) ≈ 1.4e-7 rad at most.
    - wrist (sin q5 = 0: axes 4 and 6 aligned): only q4 ± q6 is determined. ``|sin q5|`` is taken as the length of
      (x6·n, y6·n), n the normal of the arm's plane: exact there, where ``sin(acos(cos q5))`` keeps only half the
      digits (≈ 3e-8 for a q5 = 0 pose) and the q6 it implies is noise. Below ``_SING_S5`` q6 is the hint and q4
      follows from it (the pose then moves by |sin q5|·|q6 − hint| ≤ 3.2e-10 rad at most).
    - elbow (q3 = 0 or π: the arm straight or folded): cos q3 up to ``_TOL_ELBOW`` beyond ±1 is roundoff, not an
      unreachable pose; q3 keeps √ε of it there, which moves the pose by ε only.
    """
    d1, a2, a3, d4, d5, d6 = d[0], a[1], a[2], d[3], d[4], d[5]
    out = np.zeros((8, 6))
    ok = np.zeros(8, dtype=np.bool_)
    for r_ in range(4):
        for c_ in range(4):
            if not math.isfinite(T[r_, c_]):
                return out, ok
    px, py, pz = T[0, 3], T[1, 3], T[2, 3]
    # wrist point o5 = p − d6·z6
    o5x, o5y = px - d6 * T[0, 2], py - d6 * T[1, 2]
    r = math.hypot(o5x, o5y)
    if r < 1e-12:
        return out, ok
    s = _snap_unit(d4 / r, _SING_SHOULDER)
    if math.isnan(s):
        return out, ok
    phi = math.atan2(o5y, o5x)
    asn = math.asin(s)
    for i1 in range(2):
        t1 = phi + asn if i1 == 0 else phi + math.pi - asn
        s1, c1 = math.sin(t1), math.cos(t1)
        c5 = _clamp_unit((px * s1 - py * c1 - d4) / d6, 1e-10)
        if math.isnan(c5):
            continue
        # x6 and y6 along the normal of the arm's plane: (sin q5 cos q6, −sin q5 sin q6)
        wx = T[0, 0] * s1 - T[1, 0] * c1
        wy = T[0, 1] * s1 - T[1, 1] * c1
        h5 = math.hypot(wx, wy)  # |sin q5|
        for i5 in range(2):
            sg = 1.0 if i5 == 0 else -1.0
            s5 = sg * h5
            t5 = math.atan2(s5, c5)
            t6 = q6_hint if h5 < _SING_S5 else math.atan2(-sg * wy, sg * wx)
            s6, c6 = math.sin(t6), math.cos(t6)
            # o4 = o5 + d5·(s6·x6 + c6·y6); x4 = c5c6·x6 − c5s6·y6 − s5·z6
            o4x = o5x + d5 * (s6 * T[0, 0] + c6 * T[0, 1])
            o4y = o5y + d5 * (s6 * T[1, 0] + c6 * T[1, 1])
            o4z = pz - d6 * T[2, 2] + d5 * (s6 * T[2, 0] + c6 * T[2, 1])
            x4x = c5 * c6 * T[0, 0] - c5 * s6 * T[0, 1] - s5 * T[0, 2]
            x4y = c5 * c6 * T[1, 0] - c5 * s6 * T[1, 1] - s5 * T[1, 2]
            x4z = c5 * c6 * T[2, 0] - c5 * s6 * T[2, 1] - s5 * T[2, 2]
            X = c1 * o4x + s1 * o4y
            Y = o4z - d1
            t234 = math.atan2(x4z, c1 * x4x + s1 * x4y)
            c3 = _clamp_unit((X * X + Y * Y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3), _TOL_ELBOW)
            if math.isnan(c3):
                continue
            for i3 in range(2):
                t3 = math.acos(c3) if i3 == 0 else -math.acos(c3)
                s3 = math.sin(t3)
                t2 = math.atan2(Y, X) - math.atan2(a3 * s3, a2 + a3 * c3)
                t4 = t234 - t2 - t3
                k = 4 * i1 + 2 * i5 + i3
                out[k, 0] = _wrap(t1)
                out[k, 1] = _wrap(t2)
                out[k, 2] = _wrap(t3)
                out[k, 3] = _wrap(t4)
                out[k, 4] = _wrap(t5)
                out[k, 5] = _wrap(t6)
                ok[k] = True
    return out, ok


@numba.njit(cache=True)
def _shift_into(q: float, ref: float, lo: float, hi: float) -> float:  # pragma: no cover
    """``q + 2πk`` nearest ``ref`` inside [lo, hi]; NaN when none is."""
    c = q + TWO_PI * math.floor((ref - q) / TWO_PI + 0.5)
    if c > hi:
        c -= TWO_PI
    if c < lo:
        c += TWO_PI
    if c < lo or c > hi:
        return math.nan
    return c


@numba.njit(cache=True)
def _ik_limited_kernel(d: FloatArray, a: FloatArray, lo: FloatArray, hi: FloatArray, T: FloatArray,
                       q_ref: FloatArray, q6_hint: float) -> tuple[FloatArray, np.ndarray]:  # pragma: no cover
    """All branches, each joint shifted by 2πk to the value nearest ``q_ref`` inside the limits."""
    sol, ok = _ik_kernel(d, a, T, q6_hint)
    for k in range(8):
        if not ok[k]:
            continue
        for j in range(6):
            v = _shift_into(sol[k, j], q_ref[j], lo[j], hi[j])
            if math.isnan(v):
                ok[k] = False
                break
            sol[k, j] = v
    return sol, ok


@numba.njit(cache=True)
def _ik_limited_ref_kernel(d: FloatArray, a: FloatArray, lo: FloatArray, hi: FloatArray, T: FloatArray,
                           q_ref: FloatArray) -> tuple[FloatArray, np.ndarray]:  # pragma: no cover
    """:func:`_ik_limited_kernel` with ``q_ref[5]`` as the hint (one argument fewer to dispatch from Python)."""
    return _ik_limited_kernel(d, a, lo, hi, T, q_ref, q_ref[5])


@numba.njit(cache=True)
def _ik_nearest_kernel(d: FloatArray, a: FloatArray, lo: FloatArray, hi: FloatArray, T: FloatArray,
                       q_ref: FloatArray) -> tuple[FloatArray, bool]:  # pragma: no cover
    sol, ok = _ik_limited_kernel(d, a, lo, hi, T, q_ref, q_ref[5])
    best = -1
    best_cost = math.inf
    for k in range(8):
        if not ok[k]:
            continue
        cost = 0.0
        for j in range(6):
            e = sol[k, j] - q_ref[j]
            cost += e * e
        if cost < best_cost:
            best_cost = cost
            best = k
    if best < 0:
        return np.zeros(6), False
    return sol[best].copy(), True


# ---------------------------------------------------------------- pinocchio at run time
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class _PinocchioKinematics:
    """One arm's pinocchio model (shared, read-only), its flange frame and a pool of scratch ``Data``.

    Every call borrows a ``Data`` from the pool for its whole duration, so calls that overlap in time never share
    one (see the module docstring); a new one is created only when every pooled ``Data`` is in use.
    """

    __slots__ = ("_free", "frame_id", "model")

    def __init__(self, model: Any, data: Any) -> None:
        self.model = model
        self.frame_id: int = model.getFrameId("tool0")
        self._free: deque[Any] = deque([data])

    def _borrow(self) -> Any:
        try:
            return self._free.pop()
        except IndexError:
            return self.model.createData()

    def fk(self, q_rad: FloatArray) -> FloatArray:
        """Flange pose (4, 4) for joints ``q_rad`` (6,) float64, m."""
        data = self._borrow()
        try:
            pin.forwardKinematics(self.model, data, q_rad)
            T: FloatArray = pin.updateFramePlacement(self.model, data, self.frame_id).homogeneous
        finally:
            self._free.append(data)
        return T

    def jacobian(self, q_rad: FloatArray) -> FloatArray:
        """Flange Jacobian (6, 6), base-frame linear (m/rad) then angular (rad/rad) rows, C-contiguous."""
        data = self._borrow()
        try:
            J = pin.computeFrameJacobian(self.model, data, q_rad, self.frame_id, _LWA)
        finally:
            self._free.append(data)
        return np.ascontiguousarray(J)

    def pool_size(self) -> int:
        """How many ``Data`` the pool holds now (all of them while no call is in flight)."""
        return len(self._free)


# ---------------------------------------------------------------- models
@dataclass(frozen=True)
class URModel:
    """One UR arm: DH table, joint limits and joint speed limits.

    Attributes:
        name: "UR5", "UR10e", ….
        d_m, a_m, alpha_rad: the DH table (6 each), metres / radians.
        q_min_rad, q_max_rad: joint position limits (6 each), rad.
        max_joint_speed_rad_s: per-joint speed limit (6), rad/s (the controller's nominal maxima).
        reach_m: nominal reach (UR's data sheet), m.
    """

    name: str
    d_m: tuple[float, ...]
    a_m: tuple[float, ...]
    alpha_rad: tuple[float, ...] = _ALPHA_UR
    q_min_rad: tuple[float, ...] = (-TWO_PI,) * 6
    q_max_rad: tuple[float, ...] = (TWO_PI,) * 6
    max_joint_speed_rad_s: tuple[float, ...] = (math.pi,) * 6
    reach_m: float = 0.85
    _d: FloatArray = field(init=False, repr=False, compare=False)
    _a: FloatArray = field(init=False, repr=False, compare=False)
    _alpha: FloatArray = field(init=False, repr=False, compare=False)
    _lo: FloatArray = field(init=False, repr=False, compare=False)
    _hi: FloatArray = field(init=False, repr=False, compare=False)
    _dh: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for attr, src in (("_d", self.d_m), ("_a", self.a_m), ("_alpha", self.alpha_rad),
                          ("_lo", self.q_min_rad), ("_hi", self.q_max_rad)):
            arr = np.array(src, dtype=np.float64)
            if arr.shape != (6,):
                raise ConfigError(f"URModel {self.name}: {attr.strip('_')} needs 6 values, got {len(src)}",
                                  "give one value per joint")
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        dh = np.array([self._d, self._a, self._alpha])
        dh.setflags(write=False)
        object.__setattr__(self, "_dh", dh)

    def __reduce__(self) -> tuple[type[URModel], tuple[Any, ...]]:
        """Pickle as the constructor's arguments: the pinocchio objects stay behind and are rebuilt on first use."""
        return URModel, tuple(getattr(self, f.name) for f in fields(self) if f.init)

    def _pinocchio(self) -> _PinocchioKinematics:
        """The pinocchio objects (in ``__dict__``, outside the dataclass fields), built on first use; when two
        threads race here, ``dict.setdefault`` keeps the first one stored and both use it."""
        kin: _PinocchioKinematics | None = self.__dict__.get("_pin")
        if kin is None:
            kin = self.__dict__.setdefault("_pin", _PinocchioKinematics(*self.to_pinocchio()))
        return kin

    @property
    def dh_table(self) -> FloatArray:
        """The DH table as rows d (m), a (m), alpha (rad), shape (3, 6), read-only: what the compiled kernels that
        call ``_fk_kernel`` / ``_jacobian_kernel`` take (``dh[0], dh[1], dh[2]``)."""
        return self._dh

    @property
    def q_min(self) -> FloatArray:
        """Lower joint limits (6,), rad (read-only)."""
        return self._lo

    @property
    def q_max(self) -> FloatArray:
        """Upper joint limits (6,), rad (read-only)."""
        return self._hi

    def with_limits(self, q_min_rad: FloatArray | tuple[float, ...],
                    q_max_rad: FloatArray | tuple[float, ...]) -> URModel:
        """A copy with other joint position limits (rad).

        The copy has the same DH table, so it shares this model's pinocchio objects when they are built already
        (FK and the Jacobian ignore joint limits; the pool is safe to share): no set-up cost on its first call.
        """
        limited = URModel(self.name, self.d_m, self.a_m, self.alpha_rad, tuple(map(float, q_min_rad)),
                          tuple(map(float, q_max_rad)), self.max_joint_speed_rad_s, self.reach_m)
        kin = self.__dict__.get("_pin")
        if kin is not None:
            limited.__dict__["_pin"] = kin
        return limited

    def fk(self, q_rad: FloatArray) -> FloatArray:
        """Flange pose ``T_base_tool`` (4, 4) in the controller's base frame, metres, for joints ``q_rad`` (6,), rad.

        A new float64 C-contiguous array each call (pinocchio; safe to call from several threads at once).
        """
        return self._pinocchio().fk(np.asarray(q_rad, dtype=np.float64))

    def jacobian(self, q_rad: FloatArray) -> FloatArray:
        """Geometric Jacobian (6, 6) of the flange in the base frame: rows 0–2 flange-origin linear velocity
        (m/s per rad/s), rows 3–5 angular velocity (rad/s per rad/s). A new float64 C-contiguous array each call
        (pinocchio, ``LOCAL_WORLD_ALIGNED``; safe to call from several threads at once)."""
        return self._pinocchio().jacobian(np.asarray(q_rad, dtype=np.float64))

    def ik(self, T_base_tool: FloatArray, q_ref_rad: FloatArray | None = None, *,
           q6_hint_rad: float | None = None) -> FloatArray:
        """Every closed-form solution (n, 6), n ≤ 8, inside the joint limits, rad.

        Each joint is the 2π-equivalent nearest ``q_ref_rad`` (default: zeros) inside the limits. At the wrist
        singularity (sin q5 = 0: axes 4 and 6 aligned, only q4 ± q6 fixed by the pose) the branch is the family
        member with q6 = ``q6_hint_rad`` (default ``q_ref_rad[5]``, or 0 without ``q_ref_rad``; ros-industrial's
        ur_kinematics calls it ``q6_des``): pass the current q6 and the solutions contain the configuration that
        produced the pose. Where branches meet (singular poses) rows repeat. A non-finite or unreachable pose gives
        an empty (0, 6) array; so does a wrist-singular pose whose hinted member is out of reach.
        """
        ref = np.zeros(6) if q_ref_rad is None else np.asarray(q_ref_rad, dtype=np.float64)
        T = np.asarray(T_base_tool, dtype=np.float64)
        if q6_hint_rad is None:
            sol, ok = _ik_limited_ref_kernel(self._d, self._a, self._lo, self._hi, T, ref)
        else:
            sol, ok = _ik_limited_kernel(self._d, self._a, self._lo, self._hi, T, ref, float(q6_hint_rad))
        return sol[ok]  # type: ignore[no-any-return]

    def ik_nearest(self, T_base_tool: FloatArray, q_ref_rad: FloatArray) -> FloatArray | None:
        """The solution nearest ``q_ref_rad`` (least sum of squared joint differences) inside the limits, or None.

        At the wrist singularity q6 is ``q_ref_rad[5]`` (see :meth:`ik`), so seeded with the joints that produced
        the pose it returns them (to 2π).
        """
        q, ok = _ik_nearest_kernel(self._d, self._a, self._lo, self._hi,
                                   np.asarray(T_base_tool, dtype=np.float64), np.asarray(q_ref_rad, dtype=np.float64))
        return q if ok else None  # type: ignore[no-any-return]

    def to_pinocchio(self) -> tuple[object, object]:
        """A new pinocchio ``(model, data)`` built from the same DH table; its frame ``"tool0"`` is the flange.

        Joint i is a revolute z joint at the placement ``Tz(d) Tx(a) Rx(α)`` of link i−1, so that
        ``oMi = A_1 ⋯ A_i``; the flange frame sits at link 6's placement.
        """
        model = pin.Model()
        parent = 0
        placement = pin.SE3.Identity()
        for i in range(6):
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
            model.appendBodyToJoint(parent, pin.Inertia.Zero(), pin.SE3.Identity())
            placement = _dh_se3(self.d_m[i], self.a_m[i], self.alpha_rad[i])
        model.lowerPositionLimit = self._lo.copy()
        model.upperPositionLimit = self._hi.copy()
        model.addFrame(pin.Frame("tool0", parent, 0, placement, pin.FrameType.OP_FRAME))
        return model, model.createData()


def _dh_se3(d: float, a: float, alpha: float) -> Any:
    """``Tz(d) Tx(a) Rx(α)`` as a pinocchio SE3 (the z rotation is the joint's)."""
    T = np.eye(4)
    T[2, 3] = d
    T[0, 3] = a
    c, s = math.cos(alpha), math.sin(alpha)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return pin.SE3(T)


# Published UR DH parameters (d, a in metres); speeds from UR's data sheets.
_DEG = math.pi / 180.0
UR3 = URModel("UR3", (0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819), (0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0),
              max_joint_speed_rad_s=(math.pi,) * 3 + (2 * math.pi,) * 3, reach_m=0.5)
UR5 = URModel("UR5", (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823), (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
              reach_m=0.85)
UR10 = URModel("UR10", (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922), (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0),
               max_joint_speed_rad_s=(120 * _DEG, 120 * _DEG) + (math.pi,) * 4, reach_m=1.3)
UR3e = URModel("UR3e", (0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921), (0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0),
               max_joint_speed_rad_s=(math.pi,) * 3 + (2 * math.pi,) * 3, reach_m=0.5)
UR5e = URModel("UR5e", (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996), (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
               reach_m=0.85)
UR10e = URModel("UR10e", (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655), (0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0),
                max_joint_speed_rad_s=(120 * _DEG, 120 * _DEG) + (math.pi,) * 4, reach_m=1.3)

MODELS: dict[str, URModel] = {m.name: m for m in (UR3, UR5, UR10, UR3e, UR5e, UR10e)}


def model_by_name(name: str) -> URModel:
    """The model called ``name`` ("UR5", "UR10e", …; case-insensitive); :class:`ConfigError` when unknown."""
    for key, model in MODELS.items():
        if key.lower() == name.strip().lower():
            return model
    raise ConfigError(f"unknown robot model {name!r}", f"use one of {', '.join(MODELS)}")


_RZ_PI = np.diag([-1.0, -1.0, 1.0, 1.0])


def base_to_ros_base_link(T_base_tool: FloatArray) -> FloatArray:
    """A pose in the controller's base frame expressed in the ROS URDF ``base_link`` (180° about z)."""
    return _RZ_PI @ np.asarray(T_base_tool, dtype=np.float64)  # type: ignore[no-any-return]


def ros_base_link_to_base(T_baselink_tool: FloatArray) -> FloatArray:
    """Inverse of :func:`base_to_ros_base_link` (the rotation is its own inverse)."""
    return _RZ_PI @ np.asarray(T_baselink_tool, dtype=np.float64)  # type: ignore[no-any-return]


@numba.njit(cache=True)
def _cond_kernel(J: FloatArray) -> float:  # pragma: no cover
    s = np.linalg.svd(J)[1]
    if s[-1] <= 0.0:
        return math.inf
    return float(s[0] / s[-1])


def manipulability_condition(J: FloatArray) -> float:
    """Condition number σ_max / σ_min of a (6, 6) Jacobian (inf when singular) — MoveIt Servo's singularity
    measure (the linear rows in m, the angular in rad: the same mixed units MoveIt Servo uses)."""
    return float(_cond_kernel(np.ascontiguousarray(J, dtype=np.float64)))


def fk_numba(model: URModel, q_rad: FloatArray) -> FloatArray:
    """:meth:`URModel.fk` computed by our numba DH kernel instead of pinocchio: the independent reference the tests
    compare pinocchio with, and an alternative the bench times. Not used at run time."""
    return _fk_kernel(model._d, model._a, model._alpha, np.asarray(q_rad, dtype=np.float64))  # type: ignore[no-any-return]


def jacobian_numba(model: URModel, q_rad: FloatArray) -> FloatArray:
    """:meth:`URModel.jacobian` computed by our numba DH kernel instead of pinocchio (reference and bench only)."""
    return _jacobian_kernel(model._d, model._a, model._alpha, np.asarray(q_rad, dtype=np.float64))  # type: ignore[no-any-return]


def warm_up(*models: URModel) -> None:
    """Load (or compile) the run-time numba kernels and build the pinocchio objects of ``models`` (default:
    :data:`UR5`) now, so that neither JIT nor set-up time lands in a timed loop."""
    q = np.array([0.1, -1.2, 1.3, -1.5, -1.4, 0.2])
    for model in models or (UR5,):
        T = model.fk(q)
        model.ik(T, q)
        model.ik(T, q, q6_hint_rad=q[5])
        model.ik_nearest(T, q)
        manipulability_condition(model.jacobian(q))
