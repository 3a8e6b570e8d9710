"""The robust profile on real RealSense SR305 frames (tests/data/sr305_hands): the target lies on the person.

"On the person", checked independently of the code under test, per frame:
- real support: at least MIN_SUPPORT valid points within 15 mm (3-D, brute force over every pixel);
- on a large surface: after a 1 cm VoxelGrid, the voxels linked at ≤ 3 cm (PCL-style Euclidean clusters) form a
  cluster of at least MIN_CLUSTER_VOXELS around the target (a hand with its arm has 360+; the frames' stray near
  pixels and speckle clusters have 1–6);
- at the front of that surface: its range is at most the cluster's 1st-percentile range + 30 mm;
- not at the image border (BORDER_PX).
The same checker rejects the plain nearest pixel in the frames that have a stray near pixel, so it can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from follow.frames import CameraInfo, DepthFrame, FloatArray, depth_to_points, project
from follow.perception import Pipeline, make_pipeline
from follow.perception.voxel import voxel_grid
from follow.profile import load_profile

DATA = Path(__file__).resolve().parents[1] / "data" / "sr305_hands"
FRAMES = sorted(DATA.glob("*/*.png")) if DATA.is_dir() else []
needs_data = pytest.mark.skipif(not FRAMES, reason=f"SR305 frames not found at {DATA}")

SR305 = CameraInfo(640, 480, 476.007, 476.007, 313.683, 242.755, frame_id="sr305_depth_optical")
UNIT_M = 0.000125
# the SR305's working range (its dataset's maximum depth is 1.5 m); the hand comes as near as 0.46 m
CROP = ["perception.crop.min_depth_m=0.2", "perception.crop.max_depth_m=1.5"]
MIN_SUPPORT = 50
SUPPORT_RADIUS_M = 0.015
MIN_CLUSTER_VOXELS = 200
CLUSTER_LEAF_M = 0.01
CLUSTER_TOL_M = 0.03
FRONT_TOL_M = 0.03
BORDER_PX = 8


def load(path: Path) -> DepthFrame:
    from PIL import Image

    with Image.open(path) as image:
        depth = np.asarray(image).astype(np.uint16)
    assert depth.shape == (480, 640)
    return DepthFrame(0.0, depth, UNIT_M, SR305)


class OnPerson:
    """The independent checker for one frame."""

    def __init__(self, frame: DepthFrame) -> None:
        pts = depth_to_points(frame.depth_m(), SR305).reshape(-1, 3)
        self.points = pts[np.isfinite(pts).all(axis=1)].astype(np.float64)
        self.voxels = voxel_grid(self.points.astype(np.float32), CLUSTER_LEAF_M).astype(np.float64)
        self.tree = cKDTree(self.voxels)
        pairs = self.tree.query_pairs(CLUSTER_TOL_M, output_type="ndarray")
        n = len(self.voxels)
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        self.labels = connected_components(graph, directed=False)[1]
        self.sizes = np.bincount(self.labels)

    def problems(self, p_m: FloatArray | None) -> list[str]:
        """Why ``p_m`` is not on the person (empty when it is)."""
        if p_m is None:
            return ["no target"]
        out = []
        support = int(np.count_nonzero(np.linalg.norm(self.points - p_m, axis=1) <= SUPPORT_RADIUS_M))
        if support < MIN_SUPPORT:
            out.append(f"support {support} < {MIN_SUPPORT}")
        dist_m, i = self.tree.query(p_m)
        cluster = self.labels[i]
        if dist_m > CLUSTER_LEAF_M or self.sizes[cluster] < MIN_CLUSTER_VOXELS:
            out.append(f"cluster of {self.sizes[cluster]} voxels at {dist_m * 1000:.1f} mm")
        front_m = float(np.percentile(np.linalg.norm(self.voxels[self.labels == cluster], axis=1), 1))
        if np.linalg.norm(p_m) > front_m + FRONT_TOL_M:
            out.append(f"range {np.linalg.norm(p_m):.3f} m behind the surface's front {front_m:.3f} m")
        u, v = project(p_m[None, :], SR305)[0]
        if min(u, v, SR305.width - 1 - u, SR305.height - 1 - v) < BORDER_PX:
            out.append(f"at the image border (u {u:.0f}, v {v:.0f})")
        return out


@pytest.fixture(scope="module")
def robust() -> Pipeline:
    return make_pipeline(load_profile("robust", CROP).perception, SR305)


@pytest.fixture(scope="module")
def checked(robust: Pipeline) -> dict[str, tuple[list[str], list[str]]]:
    """Per frame: the checker's problems with the robust target, and with the plain nearest pixel."""
    out = {}
    for path in FRAMES:
        frame = load(path)
        robust.reset()  # the frames are 20 camera frames apart: no fingertip to carry from one to the next
        det = robust.process(frame)
        check = OnPerson(frame)
        out[f"{path.parent.name}/{path.name}"] = (check.problems(det.point_m), check.problems(det.raw_nearest_m))
    return out


@needs_data
def test_there_are_nineteen_frames() -> None:
    assert len(FRAMES) == 19


@needs_data
@pytest.mark.parametrize("name", [f"{p.parent.name}/{p.name}" for p in FRAMES])
def test_robust_target_lies_on_the_person(checked: dict[str, tuple[list[str], list[str]]], name: str) -> None:
    problems, _ = checked[name]
    assert problems == [], f"{name}: {problems}"


@needs_data
def test_the_checker_rejects_the_plain_nearest_pixel_on_stray_pixels(
        checked: dict[str, tuple[list[str], list[str]]]) -> None:
    rejected = {name for name, (_, raw) in checked.items() if raw}
    # 231615 holds the stray near pixels the dataset notes; 230536 has flying pixels in front of the hand
    assert len(rejected) >= 5, rejected
    assert any(name.startswith("20210326-231615/") for name in rejected)


# ---------------------------------------------------------------- no hopping between fingertips (perception.tracking)
@pytest.fixture(scope="module")
def hop_jumps() -> dict[bool, np.ndarray]:
    """Frame-to-frame jumps (mm) over each real frame played 30 times with fresh sensor noise, tracking off / on."""
    from bench.perception import sr305_jumps

    return {tracking: sr305_jumps(tracking) for tracking in (False, True)}


@needs_data
def test_tracking_stops_the_hops_between_fingertips(hop_jumps: dict[bool, np.ndarray]) -> None:
    off, on = hop_jumps[False], hop_jumps[True]
    assert np.count_nonzero(off > 60.0) >= 5, "the plain robust point no longer hops: the check says nothing"
    assert np.count_nonzero(on > 60.0) == 0
    assert np.percentile(on, 95) < 0.5 * np.percentile(off, 95)


@needs_data
@pytest.mark.parametrize("name", [f"{p.parent.name}/{p.name}" for p in FRAMES])
def test_tracked_targets_lie_on_the_person(name: str) -> None:
    """Tracking chooses among supported candidates only: over 10 noisy replays of a frame, every candidate it
    follows passes the same checker as the clean frame's."""
    from bench.perception import noisy_sr305

    pipe = make_pipeline(load_profile("robust", [*CROP, "perception.tracking.enabled=true"]).perception, SR305)
    frame = load(DATA / name)
    check = OnPerson(frame)
    rng = np.random.default_rng(7)
    for k in range(10):
        det = pipe.process(noisy_sr305(np.asarray(frame.depth), rng, k / 30.0))
        assert det.tracking is not None and det.candidates_m is not None and det.tracking.chosen >= 0
        # the chosen candidate's own pixel (the refinement after it is the robust path's, tracking or not)
        seed = det.candidates_m[det.tracking.chosen]
        assert check.problems(seed) == [], f"{name} replay {k} ({det.tracking.action})"


@needs_data
def test_hands_profile_takes_a_fingertip_on_the_person_in_real_frames() -> None:
    """Fingertips by shape (the ``hands`` profile) on the real frames: the followed tip of a first frame passes the
    same checker as the robust target, in all but the frames where no fingertip shows."""
    pipe = make_pipeline(load_profile("hands", [*CROP, "perception.tracking.acquire_s=0"]).perception, SR305)
    on, problems = 0, {}
    for path in FRAMES:
        pipe.reset()
        frame = load(path)
        det = pipe.process(frame)
        found = OnPerson(frame).problems(det.point_m)
        on += not found
        problems[f"{path.parent.name}/{path.name}"] = found
    assert on >= 17, problems
