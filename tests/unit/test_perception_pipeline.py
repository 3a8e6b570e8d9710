"""The engine-facing perception API on small synthetic frames (a wall, a fingertip cap, speckles)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from follow.frames import CameraInfo, DepthFrame
from follow.perception import Detection, make_pipeline
from follow.profile import CropConfig, NearestConfig, PerceptionConfig, RorConfig, SorConfig, VoxelConfig

INFO = CameraInfo(160, 120, 120.0, 120.0, 79.5, 59.5)
TIP_UV = (70, 60)
TIP_Z_M = 0.9


def scene(speckle: bool = True, dtype: type = np.uint16) -> DepthFrame:
    """A wall at 1.5 m with a spherical fingertip cap (radius 2 cm) whose apex is at 0.9 m, plus a near speckle."""
    v, u = np.mgrid[0 : INFO.height, 0 : INFO.width]
    z = np.full((INFO.height, INFO.width), 1.5)
    # the cap: z = apex + R − sqrt(R² − ρ²), ρ the lateral distance at the apex depth
    rho = np.hypot(u - TIP_UV[0], v - TIP_UV[1]) * TIP_Z_M / INFO.fx
    cap = rho < 0.02
    z[cap] = TIP_Z_M + 0.02 - np.sqrt(0.02**2 - rho[cap] ** 2)
    if speckle:
        z[20, 130] = 0.6
        z[90:92, 30:32] = 0.7  # a 2×2 speckle cluster
    if dtype is np.uint16:
        return DepthFrame(0.0, np.round(z * 1000).astype(np.uint16), 0.001, INFO)
    return DepthFrame(0.0, z.astype(np.float32), 1.0, INFO)


def tip_point() -> np.ndarray:
    u, v = TIP_UV
    return np.array([(u - INFO.cx) / INFO.fx * TIP_Z_M, (v - INFO.cy) / INFO.fy * TIP_Z_M, TIP_Z_M])


def robust_cfg(backend: str, **filters: object) -> PerceptionConfig:
    return PerceptionConfig(backend=backend,  # type: ignore[arg-type]
                            nearest=NearestConfig(method="robust", min_support=5, min_support_fraction=0.1,
                                                  refine_radius_m=0.004),
                            **filters)  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", ["exact", "fast"])
def test_raw_nearest_lands_on_the_speckle_robust_on_the_tip(backend: str) -> None:
    frame = scene()
    raw = make_pipeline(PerceptionConfig(backend=backend), INFO).process(frame)  # type: ignore[arg-type]
    assert raw.point_m is not None and raw.point_m[2] == pytest.approx(0.6, abs=1e-6)
    assert raw.raw_nearest_m is not None and raw.raw_nearest_m[2] == pytest.approx(0.6, abs=1e-6)
    det = make_pipeline(robust_cfg(backend), INFO).process(frame)
    assert det.point_m is not None, det.reason
    assert np.linalg.norm(det.point_m - tip_point()) < 0.004
    assert 0.5 <= det.confidence <= 1.0
    assert det.reason == ""


def test_backends_agree_on_the_robust_target() -> None:
    frame = scene()
    a = make_pipeline(robust_cfg("exact"), INFO).process(frame)
    b = make_pipeline(robust_cfg("fast"), INFO).process(frame)
    assert a.point_m is not None and b.point_m is not None
    np.testing.assert_allclose(a.point_m, b.point_m, atol=1e-5)
    assert a.confidence == pytest.approx(b.confidence)


@pytest.mark.parametrize("backend", ["exact", "fast"])
@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_stage_points_follow_the_chain_and_timer_fills_stage_ms(backend: str, dtype: type) -> None:
    cfg = PerceptionConfig(backend=backend, crop=CropConfig(min_depth_m=0.5, max_depth_m=1.2),  # type: ignore[arg-type]
                           voxel=VoxelConfig(enabled=True, leaf_m=0.01), ror=RorConfig(enabled=True, radius_m=0.03,
                                                                                        min_neighbors=3),
                           sor=SorConfig(enabled=True, k=8, std_mul=1.0))
    det = make_pipeline(cfg, INFO, timer=time.perf_counter).process(scene(dtype=dtype))
    sp = det.stage_points
    # the wall (1.5 m) is cropped away; the cap and the speckles stay
    n_cap = int(np.count_nonzero(scene().depth <= 1200))
    assert sp["input"] == INFO.width * INFO.height and sp["crop"] == n_cap
    assert sp["crop"] > sp["voxel"] >= sp["ror"] >= sp["sor"] > 0
    assert list(sp)[-4:] == ["crop", "voxel", "ror", "sor"]
    assert {"crop", "voxel", "ror", "sor", "nearest"} <= set(det.stage_ms)
    assert all(v >= 0.0 for v in det.stage_ms.values())
    # ROR (3 others within 3 cm) removes both speckles, so the plain nearest is on the cap
    assert det.point_m is not None and det.point_m[2] < 0.95


def test_no_timer_means_no_stage_ms() -> None:
    det = make_pipeline(robust_cfg("fast"), INFO).process(scene())
    assert det.stage_ms == {}


@pytest.mark.parametrize("backend", ["exact", "fast"])
@pytest.mark.parametrize("bad", ["zeros", "nan", "inf", "saturated", "negative"])
def test_bad_pixel_data_gives_no_target_not_an_exception(backend: str, bad: str) -> None:
    if bad == "zeros":
        frame = DepthFrame(0.0, np.zeros((INFO.height, INFO.width), np.uint16), 0.001, INFO)
    elif bad == "saturated":
        frame = DepthFrame(0.0, np.full((INFO.height, INFO.width), 65535, np.uint16), 0.001, INFO)
    else:
        value = {"nan": np.nan, "inf": np.inf, "negative": -1.0}[bad]
        frame = DepthFrame(0.0, np.full((INFO.height, INFO.width), value, np.float32), 1.0, INFO)
    for cfg in (robust_cfg(backend), robust_cfg(backend, voxel=VoxelConfig(enabled=True), sor=SorConfig(enabled=True)),
                PerceptionConfig(backend=backend)):  # type: ignore[arg-type]
        det = make_pipeline(cfg, INFO).process(frame)
        assert isinstance(det, Detection)
        assert det.point_m is None and det.confidence == 0.0 and det.reason
        if bad != "saturated":
            assert det.raw_nearest_m is None


def test_wrong_frame_size_is_reported_not_raised() -> None:
    pipe = make_pipeline(robust_cfg("fast"), INFO)
    frame = DepthFrame(0.0, np.full((10, 20), 1000, np.uint16), 0.001, INFO)
    det = pipe.process(frame)
    assert det.point_m is None and "20×10" in det.reason


def test_speckles_only_scene_has_no_robust_target() -> None:
    z = np.zeros((INFO.height, INFO.width), np.uint16)
    z[58, 78] = 800
    z[50:52, 50:52] = 900
    frame = DepthFrame(0.0, z, 0.001, INFO)
    for backend in ("exact", "fast"):
        det = make_pipeline(robust_cfg(backend), INFO).process(frame)
        assert det.point_m is None and "support" in det.reason
        assert det.raw_nearest_m is not None and det.raw_nearest_m[2] == pytest.approx(0.8)
