"""Mapping: the thesis' axis map on relative motion, deadband, extrinsic, workspace clamp, the smoother's horizon."""

from __future__ import annotations

import numpy as np
import pytest

from follow.mapping import TargetMapper, reference_positions
from follow.profile import MappingConfig, SafetyConfig, SmoothingConfig, load_profile
from follow.smoothing import AdaptivePredictor, make_smoother

T0 = np.eye(4)
T0[:3, 3] = [-0.367, -0.338, 0.432]


def test_thesis_axis_map_on_relative_motion() -> None:
    m = TargetMapper(MappingConfig(deadband_m=0.0), SafetyConfig(), T0)
    first = m.update(np.array([0.02, 0.03, 1.05]), 0.0)
    assert first.published and np.allclose(first.T_base_goal[:3, 3], T0[:3, 3])  # type: ignore[index]
    # camera +X → robot +X; camera +Y → robot +Z; camera +Z (away) → robot −Y
    g = m.update(np.array([0.02 + 0.05, 0.03 + 0.02, 1.05 + 0.10]), 0.1)
    assert g.T_base_goal is not None
    assert g.T_base_goal[:3, 3] == pytest.approx(T0[:3, 3] + [0.05, -0.10, 0.02])
    assert np.allclose(g.T_base_goal[:3, :3], np.eye(3))  # the start orientation is kept


def test_deadband_holds_small_motion() -> None:
    m = TargetMapper(MappingConfig(deadband_m=0.01), SafetyConfig(), T0)
    m.update(np.array([0.0, 0.0, 1.0]), 0.0)
    small = m.update(np.array([0.006, 0.0, 1.0]), 0.1)
    assert not small.published
    assert small.T_base_goal[:3, 3] == pytest.approx(T0[:3, 3])  # type: ignore[index]
    big = m.update(np.array([0.012, 0.0, 1.0]), 0.2)
    assert big.published
    assert big.T_base_goal[0, 3] == pytest.approx(T0[0, 3] + 0.012)  # type: ignore[index]


def test_missing_or_nan_target_keeps_last_goal() -> None:
    m = TargetMapper(MappingConfig(deadband_m=0.0), SafetyConfig(), T0)
    assert m.update(None, 0.0).T_base_goal is None
    m.update(np.array([0.0, 0.0, 1.0]), 0.1)
    g = m.update(np.array([np.nan, 0.0, 1.0]), 0.2)
    assert not g.published and g.T_base_goal is not None


def test_workspace_clamp() -> None:
    safety = SafetyConfig(workspace_min_m=(-0.5, -0.5, 0.3), workspace_max_m=(0.5, 0.5, 0.6))
    m = TargetMapper(MappingConfig(deadband_m=0.0), safety, T0)
    m.update(np.array([0.0, 0.0, 1.0]), 0.0)
    g = m.update(np.array([0.0, 1.0, 1.0]), 0.1)  # camera +Y 1 m → robot z far above the box
    assert g.clamped
    assert g.T_base_goal[2, 3] == pytest.approx(0.6)  # type: ignore[index]
    g = m.update(np.array([0.0, -1.0, 1.0]), 0.2)  # and far below it
    assert g.T_base_goal[2, 3] == pytest.approx(0.3)  # type: ignore[index]


def test_extrinsic_absolute_and_relative() -> None:
    ext = ((0.0, 0.0, 1.0, 0.1), (-1.0, 0.0, 0.0, 0.2), (0.0, -1.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
    absolute = TargetMapper(MappingConfig(extrinsic=ext, mode="absolute", deadband_m=0.0), SafetyConfig(), T0)
    g = absolute.update(np.array([0.1, 0.2, 0.5]), 0.0)
    assert g.T_base_goal[:3, 3] == pytest.approx([0.1 + 0.5, 0.2 - 0.1, 0.3 - 0.2])  # type: ignore[index]
    relative = TargetMapper(MappingConfig(extrinsic=ext, deadband_m=0.0), SafetyConfig(), T0)
    relative.update(np.array([0.0, 0.0, 1.0]), 0.0)
    g = relative.update(np.array([0.0, 0.0, 1.1]), 0.1)
    assert g.T_base_goal[:3, 3] == pytest.approx(T0[:3, 3] + [0.1, 0.0, 0.0])  # type: ignore[index]


def test_reference_positions_match_the_mapper() -> None:
    tips = np.array([[0.0, 0.0, 1.0], [0.05, 0.01, 1.1], [0.02, -0.03, 0.9]])
    ref = reference_positions(tips, MappingConfig(), T0[:3, 3])
    m = TargetMapper(MappingConfig(deadband_m=0.0), SafetyConfig(), T0)
    goals = [m.update(p, float(i)).T_base_goal[:3, 3] for i, p in enumerate(tips)]  # type: ignore[index]
    assert np.allclose(ref, np.array(goals))


def test_arm_delay_is_added_to_the_adaptive_horizon_once() -> None:
    """The engine passes the identified arm delay every frame: the horizon is predict_s + the latest delay (s),
    never a running sum."""
    smoother = make_smoother(SmoothingConfig(type="adaptive", predict_s=0.045))
    assert isinstance(smoother, AdaptivePredictor)
    m = TargetMapper(MappingConfig(deadband_m=0.0), SafetyConfig(), T0, smoother)
    m.set_arm_delay_s(0.037)
    m.set_arm_delay_s(0.037)
    assert smoother.horizon_s == pytest.approx(0.082)
    m.set_arm_delay_s(-1.0)  # not identified yet / nonsense: no negative prediction
    assert smoother.horizon_s == pytest.approx(0.045)


def test_adaptive_goal_at_rest_stays_within_a_millimetre() -> None:
    """A still, noisy fingertip (0.5 mm per axis at 30 Hz) mapped through the robust smoother with a 37 ms arm:
    after the first second the goal's peak-to-peak stays under 1.5 mm per axis (the input's: ≈ 3 mm)."""
    rng = np.random.default_rng(3)
    smoother = make_smoother(load_profile("robust").mapping.smoothing)
    m = TargetMapper(MappingConfig(deadband_m=0.0), SafetyConfig(), T0, smoother)
    m.set_arm_delay_s(0.037)
    goals = []
    for k in range(300):
        g = m.update(np.array([0.02, 0.03, 1.05]) + rng.normal(0.0, 0.0005, 3), k / 30.0)
        assert g.T_base_goal is not None
        goals.append(g.T_base_goal[:3, 3])
    p2p_mm = np.ptp(np.array(goals[30:]), axis=0) * 1e3
    assert np.all(p2p_mm <= 1.5)

