"""Left-packing (follow.perception.simd): the values ≤ a threshold, in order, against numpy; nothing is written at or
past ``m``; the AVX2 and the scalar forms agree."""

from __future__ import annotations

import numpy as np
import pytest

from follow.perception import simd

FORMS = [simd._pack_le_scalar] + ([simd._pack_le_avx2] if simd.HAS_AVX2 else [])


def _expected(src: np.ndarray, m: int, tg: np.float32) -> np.ndarray:
    head = src[:m]
    return head[head <= tg]


@pytest.mark.parametrize("form", FORMS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("m", [0, 1, 7, 8, 9, 15, 16, 17, 64, 137])
def test_pack_keeps_the_values_at_or_below_the_threshold_in_order(form, m: int) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(m)
    for trial in range(40):
        # ties (values drawn from a few levels) and a threshold that is one of them, or beyond every value
        src = rng.choice(np.array([0.0, 1e-6, 0.25, 0.5, 0.75, 1.0], np.float32), size=m + 9).astype(np.float32)
        src[m:] = -1.0  # past m: would pass any threshold if read
        tg = np.float32((0.0, 0.25, 0.5, 1.0, np.inf)[trial % 5])
        dst = np.full(m + 9, np.float32(7.0))
        count = form(src, m, tg, dst)
        want = _expected(src, m, tg)
        assert count == len(want)
        np.testing.assert_array_equal(dst[:count], want)
        assert np.all(dst[m:] == np.float32(7.0)), "written at or past m"


def test_the_forms_agree_on_squared_distances() -> None:
    rng = np.random.default_rng(3)
    for m in range(0, 300, 7):
        src = (rng.random(m + 8, dtype=np.float32) ** 2).astype(np.float32)
        tg = np.float32(np.quantile(src[:m], 0.2)) if m else np.float32(0.5)
        outs = []
        for form in FORMS:
            dst = np.zeros(m + 8, np.float32)
            outs.append(dst[: form(src, m, tg, dst)].copy())
        for out in outs[1:]:
            np.testing.assert_array_equal(out, outs[0])
        np.testing.assert_array_equal(outs[0], _expected(src, m, tg))


def test_lane_table_lists_the_set_lanes_in_order() -> None:
    for mask in (0, 1, 0b10000000, 0b10110010, 255):
        lanes = [lane for lane in range(8) if mask >> lane & 1]
        assert list(simd.LANE_TABLE[mask, : len(lanes)]) == lanes
        assert not simd.LANE_TABLE[mask, len(lanes):].any()
