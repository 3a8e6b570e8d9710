"""Left-packing for the numba kernels: the float32 values of an array that are ≤ a threshold, moved to the front of
another array, with 8-lane AVX2 (one compare, one table-driven ``vpermps`` and one store per 8 values, no branches).

``pack_le(src, m, tg, dst)`` writes the values of ``src[:m]`` that are ≤ ``tg`` into ``dst`` (in their order) and
returns their count; it writes ``dst`` only below index ``m`` (each 8-lane store starts at the count so far, which is at
most the group's start). Where the compiler does not target AVX2 (another CPU, or ``NUMBA_CPU_NAME`` /
``NUMBA_CPU_FEATURES`` set for portable code), ``pack_le`` is the scalar two-stream loop; both give the same values
in the same order. In the exact SOR kernel (:mod:`follow.perception.knn`) the AVX2 form made the whole statistic
about a fifth faster on a cropped Kinect v2 frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import binding, ir
from numba import njit, types
from numba.core import config
from numba.extending import intrinsic

_U0 = np.uint64(0)
_U1 = np.uint64(1)


def _lane_table() -> np.ndarray:
    """Row b (an 8-bit lane mask): the lanes whose bit is set, in ascending order, then zeros."""
    table = np.zeros((256, 8), np.int32)
    for mask in range(256):
        lanes = [lane for lane in range(8) if mask >> lane & 1]
        table[mask, : len(lanes)] = lanes
    return table


LANE_TABLE = _lane_table()


def _targets_avx2() -> bool:
    """Whether numba compiles for a host CPU with AVX2 (not for a portable target)."""
    if getattr(config, "CPU_NAME", None) or getattr(config, "CPU_FEATURES", None):
        return False
    return bool(binding.get_host_cpu_features().get("avx2", False))


HAS_AVX2 = _targets_avx2()


@intrinsic
def _pack8(typingctx: Any, src: Any, start: Any, tg: Any, dst: Any, at: Any, table: Any) -> Any:
    """The values of src[start:start + 8] that are ≤ tg, stored from dst[at] (8 lanes written); their count."""
    sig = types.int64(src, start, tg, dst, at, table)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        srcv, startv, tgv, dstv, atv, tablev = args
        i32, i64 = ir.IntType(32), ir.IntType(64)
        v8f, v8i = ir.VectorType(ir.FloatType(), 8), ir.VectorType(i32, 8)
        s = context.make_array(signature.args[0])(context, builder, srcv)
        d = context.make_array(signature.args[3])(context, builder, dstv)
        t = context.make_array(signature.args[5])(context, builder, tablev)
        vec = builder.load(builder.bitcast(builder.gep(s.data, [startv]), v8f.as_pointer()), align=4)
        lane0 = builder.insert_element(ir.Constant(v8f, ir.Undefined), tgv, ir.Constant(i32, 0))
        splat = builder.shuffle_vector(lane0, ir.Constant(v8f, ir.Undefined), ir.Constant(v8i, [0] * 8))
        mask = builder.zext(builder.bitcast(builder.fcmp_ordered("<=", vec, splat), ir.IntType(8)), i64)
        row = builder.gep(t.data, [builder.mul(mask, ir.Constant(i64, 8))])
        lanes = builder.load(builder.bitcast(row, v8i.as_pointer()), align=4)
        permps = builder.module.declare_intrinsic("llvm.x86.avx2.permps", fnty=ir.FunctionType(v8f, [v8f, v8i]))
        packed = builder.call(permps, [vec, lanes])
        builder.store(packed, builder.bitcast(builder.gep(d.data, [atv]), v8f.as_pointer()), align=4)
        return builder.call(builder.module.declare_intrinsic("llvm.ctpop", [i64]), [mask])

    return sig, codegen


@njit(cache=True, nogil=True)
def _pack_le_avx2(src, m, tg, dst):  # type: ignore[no-untyped-def]
    a = 0
    groups = m // 8
    for g in range(groups):
        a += _pack8(src, g * 8, tg, dst, a, LANE_TABLE)  # type: ignore[call-arg]
    for j in range(groups * 8, m):
        u = src[j]
        dst[a] = u
        a += 1 if u <= tg else 0
    return np.int64(a)


@njit(cache=True, nogil=True)
def _pack_le_scalar(src, m, tg, dst):  # type: ignore[no-untyped-def]
    """Two interleaved branch-free streams (the halves of ``src[:m]``), then the second stream's run moved down."""
    mu = np.uint64(m)
    h = mu >> _U1
    a = _U0
    b = h
    for j in range(h):
        u = src[j]
        w = src[h + j]
        dst[a] = u
        a += _U1 if u <= tg else _U0
        dst[b] = w
        b += _U1 if w <= tg else _U0
    for j in range(h, b):
        dst[a] = dst[j]
        a += _U1
    for j in range(h + h, mu):
        u = src[j]
        dst[a] = u
        a += _U1 if u <= tg else _U0
    return np.int64(a)


pack_le = _pack_le_avx2 if HAS_AVX2 else _pack_le_scalar
