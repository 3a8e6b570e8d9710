"""The synthetic Kinect v2 camera: a rendered scene with a scripted fingertip and Kinect-like noise.

Frames have the Kinect v2 "sd" geometry (512×424, :meth:`CameraInfo.kinect2_sd`), ``uint16`` millimetres, and carry
the ground-truth fingertip (``DepthFrame.true_tip_m``, optical frame, m; see :mod:`follow.cameras.scene` for its
definition; None in the frames of a five-finger scenario with no hand in view, :mod:`follow.cameras.hand`). Frame k
is stamped ``k / fps_hz`` and rendered at that time; its noise is drawn from a generator seeded by ``(seed, k)`` alone, so any
frame can be reproduced on its own (:func:`render_frame`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from follow.cameras.hand import nearest_point_m, render_state_depth_m
from follow.cameras.kinect_noise import apply_kinect_noise
from follow.cameras.scenarios import get_scenario
from follow.cameras.scene import rays, render_depth_m
from follow.errors import ConfigError, DeviceError
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig

DEPTH_UNIT_M = 0.001


def frame_count(config: CameraConfig) -> int:
    """Frames in the stream: those stamped before ``duration_s`` (the scenario's default when None)."""
    duration_s = config.duration_s
    if duration_s is None:
        duration_s = get_scenario(config.scenario).default_duration_s
    return max(1, math.ceil(duration_s * config.fps_hz - 1e-9))


def _render(config: CameraConfig, info: CameraInfo, t_s: float, index: int) -> DepthFrame:
    scenario = get_scenario(config.scenario)
    tip = scenario.tip_m(t_s)[0]
    state = scenario.state_at(t_s)
    clean = render_depth_m(tip, info) if state is None else render_state_depth_m(state, info)
    visible = bool(np.all(np.isfinite(tip)))
    # Speckles land nearer than the tip; with no hand in view, nearer than whatever is nearest.
    near = tip if visible else nearest_point_m(clean, info)
    sx, sy = rays(info)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, index]))
    depth_m, stats = apply_kinect_noise(clean, sx, sy, near, rng, config.noise_scale)
    depth_mm = np.rint(depth_m * np.float32(1.0 / DEPTH_UNIT_M)).astype(np.uint16)
    meta = {"flying_px": float(stats.flying_px), "dropout_px": float(stats.dropout_px),
            "speckle_px": float(stats.speckle_px)}
    return DepthFrame(stamp_s=t_s, depth=depth_mm, depth_unit_m=DEPTH_UNIT_M, info=info,
                      true_tip_m=tip if visible else None,
                      index=index, meta=meta)


def render_frame(config: CameraConfig, t_s: float) -> DepthFrame:
    """One frame of ``config``'s scenario at time ``t_s`` (s); deterministic given the seed and ``t_s``.

    The scene is rendered at exactly ``t_s``; the noise and the frame index are those of frame
    ``round(t_s · fps_hz)``, so ``render_frame(c, k / c.fps_hz)`` equals the stream's frame k byte for byte.
    """
    _check(config)
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"render_frame: t_s must be a finite time >= 0 s, got {t_s!r}")
    index = round(t_s * config.fps_hz)
    return _render(config, CameraInfo.kinect2_sd(), float(t_s), index)


def _check(config: CameraConfig) -> None:
    if config.type != "synthetic":
        raise ConfigError(f"camera.type is {config.type!r}, not 'synthetic'", "open it with its own backend")
    get_scenario(config.scenario)


class SyntheticCamera:
    """A :class:`follow.cameras.base.Camera` streaming a scripted, rendered scene (as fast as it is iterated)."""

    def __init__(self, config: CameraConfig) -> None:
        _check(config)
        self._config = config
        self._info = CameraInfo.kinect2_sd()
        self._closed = False

    @property
    def info(self) -> CameraInfo:
        """Kinect v2 sd intrinsics."""
        return self._info

    @property
    def dropped_frames(self) -> int:
        """Always 0: a rendered stream loses nothing."""
        return 0

    @property
    def frame_count(self) -> int:
        """Frames the stream will yield."""
        return frame_count(self._config)

    def frames(self) -> Iterator[DepthFrame]:
        """Frames 0 … n−1, stamped ``k / fps_hz`` s; ends after ``duration_s`` or when the camera is closed."""
        if self._closed:
            raise DeviceError("the synthetic camera is closed", "open a new one with open_synthetic()")
        for k in range(frame_count(self._config)):
            if self._closed:
                return
            yield _render(self._config, self._info, k / self._config.fps_hz, k)

    def close(self) -> None:
        """Stop the stream (safe to call twice)."""
        self._closed = True


def open_synthetic(config: CameraConfig) -> SyntheticCamera:
    """Open the synthetic camera described by ``config`` (``type: synthetic``)."""
    return SyntheticCamera(config)
