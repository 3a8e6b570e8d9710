"""The fast robust fingertip on the synthetic Kinect v2 camera: error vs ground truth, speckles rejected."""

from __future__ import annotations

import numpy as np
import pytest

from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo
from follow.perception import make_pipeline
from follow.profile import CameraConfig, CropConfig, NearestConfig, PerceptionConfig

ROBUST = PerceptionConfig(backend="fast", crop=CropConfig(enabled=True, min_depth_m=0.5, max_depth_m=1.85),
                          nearest=NearestConfig(method="robust", support_radius_m=0.015, min_support=5,
                                                min_support_fraction=0.1, refine_radius_m=0.016))


@pytest.mark.parametrize("scenario", ["thesis-xyz", "lissajous", "steps", "still"])
def test_robust_fingertip_error_and_speckles(scenario: str) -> None:
    cam = CameraConfig(scenario=scenario, seed=7)  # type: ignore[arg-type]
    pipe = make_pipeline(ROBUST, CameraInfo.kinect2_sd())
    errors_mm, raw_errors_mm = [], []
    for t_s in np.linspace(0.0, 9.5, 20):
        frame = render_frame(cam, float(t_s))
        assert frame.true_tip_m is not None
        det = pipe.process(frame)
        assert det.point_m is not None, det.reason
        errors_mm.append(float(np.linalg.norm(det.point_m - frame.true_tip_m)) * 1000)
        assert det.raw_nearest_m is not None
        raw_errors_mm.append(float(np.linalg.norm(det.raw_nearest_m - frame.true_tip_m)) * 1000)
    # the plain nearest pixel lands on speckles (placed ≥ 3 cm nearer than the tip) in most frames; robust never
    assert np.median(raw_errors_mm) > 30.0
    assert max(errors_mm) < 10.0
    assert np.percentile(errors_mm, 95) <= 3.0
