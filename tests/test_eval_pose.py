"""Odometry evaluation: ATE and RE by hand, snippets from poses and from PoseNet windows, writers, plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from undemon.eval.pose import (
    PoseMetrics,
    all_snippets,
    chain_steps,
    compute_ate,
    plot_trajectory_png,
    rotation_error,
    rotation_to_quaternion,
    snippet_poses,
    steps_from_windows,
    window_snippet,
    write_kitti_trajectory,
    write_tum_trajectory,
)
from undemon.kitti.files import read_poses


def rot_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def rot_y(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)


def pose(rotation: torch.Tensor, translation: tuple[float, float, float]) -> torch.Tensor:
    out = torch.eye(4, dtype=torch.float64)
    out[:3, :3] = rotation
    out[:3, 3] = torch.tensor(translation, dtype=torch.float64)
    return out


def curved_trajectory(n: int) -> torch.Tensor:
    """Poses of a car driving forward (z) while turning (yaw about y) and drifting in x."""
    return torch.stack([pose(rot_y(0.05 * i), (0.1 * i * i, 0.01 * i, 1.0 * i)) for i in range(n)])


GT_LINE = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]


def test_ate_perfect_prediction_is_zero() -> None:
    assert compute_ate(GT_LINE, GT_LINE) == 0.0
    assert compute_ate(GT_LINE, GT_LINE, align_scale=False) == 0.0


def test_ate_scaled_trajectory_is_zero_aligned_but_not_metric() -> None:
    half = np.array(GT_LINE) * 0.5
    assert compute_ate(GT_LINE, half) == pytest.approx(0.0, abs=1e-12)
    # Metric: errors (0, -0.5, -1) in z -> sqrt(0 + 0.25 + 1) / 3, divided by n after the square root.
    metric = compute_ate(GT_LINE, half, align_scale=False)
    assert metric == pytest.approx(math.sqrt(1.25) / 3)
    assert metric != pytest.approx(math.sqrt(1.25 / 3))  # not an RMSE


def test_ate_removes_the_first_point_offset() -> None:
    shifted = np.array(GT_LINE) + np.array([5.0, -2.0, 1.0])
    assert compute_ate(GT_LINE, shifted, align_scale=False) == pytest.approx(0.0, abs=1e-12)


def test_rotation_error_known_angles() -> None:
    gt = torch.stack([torch.eye(3, dtype=torch.float64), rot_z(0.1), rot_z(0.2)])
    pred = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    assert rotation_error(gt, pred) == pytest.approx((0 + 0.1 + 0.2) / 3)
    # An angle past 90 degrees (atan2, not asin) about a tilted axis.
    tilted = rot_z(0.3) @ rot_y(2.5) @ rot_z(0.3).T
    assert rotation_error(tilted[None], torch.eye(3)[None]) == pytest.approx(2.5)
    assert rotation_error(gt, gt) == pytest.approx(0.0, abs=1e-7)


def test_snippet_poses_are_in_the_first_frame() -> None:
    poses = torch.stack(
        [pose(torch.eye(3), (0, 0, 0)), pose(rot_y(0.5), (0, 0, 1)), pose(rot_y(0.5), (1, 0, 3))]
    )
    snippet = snippet_poses(poses, 1, 2)
    torch.testing.assert_close(snippet[0], torch.eye(4, dtype=torch.float64))
    # Frame 2 sits 1 m along x and 2 m along z of the world, seen from frame 1 rotated by 0.5 rad about y.
    expected = rot_y(0.5).T @ torch.tensor([1.0, 0.0, 2.0], dtype=torch.float64)
    torch.testing.assert_close(snippet[1, :3, 3], expected)
    assert all_snippets(poses, 2).shape == (2, 2, 4, 4)
    with pytest.raises(ValueError, match="outside"):
        snippet_poses(poses, 2, 2)


def network_windows(poses: torch.Tensor, n: int, target_index: int) -> list[torch.Tensor]:
    """What a perfect PoseNet gives for each window: T_{target→j} = inv(P_j)·P_target."""
    windows = []
    for k in range(len(poses) - n + 1):
        target = poses[k + target_index]
        windows.append(torch.stack([torch.linalg.solve(poses[k + i], target) for i in range(n)]))
    return windows


def test_window_snippet_matches_gt_snippet() -> None:
    poses = curved_trajectory(6)
    for k, window in enumerate(network_windows(poses, 3, target_index=1)):
        torch.testing.assert_close(window_snippet(window), snippet_poses(poses, k, 3))


@pytest.mark.parametrize(("n", "target_index"), [(2, 0), (3, 1), (5, 2)])
def test_chained_windows_give_the_full_trajectory(n: int, target_index: int) -> None:
    poses = curved_trajectory(9)
    steps = steps_from_windows(network_windows(poses, n, target_index), target_index)
    assert steps.shape == (8, 4, 4)
    torch.testing.assert_close(chain_steps(steps), snippet_poses(poses, 0, 9))


def test_pose_metrics_mean_and_std() -> None:
    gt = torch.stack([torch.stack([pose(torch.eye(3), tuple(p)) for p in GT_LINE])] * 2)
    pred = gt.clone()
    pred[1, :, :3, 3] *= 0.5  # second snippet: half scale -> aligned 0, metric sqrt(1.25)/3
    pred[1, 2, :3, :3] = rot_z(0.3)  # and a 0.3 rad rotation error on its last frame -> RE 0.1
    metric = PoseMetrics(keep_per_image=True)
    metric.update(gt, pred, index=[10, 11])
    out = {k: float(v) for k, v in metric.compute().items()}
    ate = math.sqrt(1.25) / 3
    assert out["ate_aligned"] == pytest.approx(0.0, abs=1e-12)
    assert out["ate_metric"] == pytest.approx(ate / 2)
    assert out["ate_metric_std"] == pytest.approx(ate / 2)  # population std of {0, ate}
    assert out["re"] == pytest.approx(0.05)
    assert out["re_std"] == pytest.approx(0.05)
    assert [row["index"] for row in metric.per_image()] == [10, 11]


def test_quaternions() -> None:
    assert rotation_to_quaternion(rot_z(0.4)) == pytest.approx((0, 0, math.sin(0.2), math.cos(0.2)))
    flip_x = torch.diag(torch.tensor([1.0, -1.0, -1.0]))  # 180 degrees about x: the trace formula fails
    assert rotation_to_quaternion(flip_x) == pytest.approx((1, 0, 0, 0), abs=1e-12)
    qx, qy, qz, qw = rotation_to_quaternion(rot_y(3.0))
    assert (qx, qz) == pytest.approx((0, 0), abs=1e-12) and math.atan2(qy, qw) * 2 == pytest.approx(3.0)


def test_trajectory_writers(tmp_path: Path) -> None:
    poses = curved_trajectory(4)
    write_kitti_trajectory(tmp_path / "traj.txt", poses)
    np.testing.assert_allclose(read_poses(tmp_path / "traj.txt"), poses.numpy(), atol=1e-8)
    write_tum_trajectory(tmp_path / "traj.tum", [0.0, 0.1, 0.2, 0.3], poses)
    lines = (tmp_path / "traj.tum").read_text().splitlines()
    assert len(lines) == 4 and lines[0] == "0.000000 0 0 0 0 0 0 1"
    fields = [float(v) for v in lines[2].split()]
    assert fields[:4] == pytest.approx([0.2, 0.4, 0.02, 2.0])
    assert fields[4:] == pytest.approx([0, math.sin(0.05), 0, math.cos(0.05)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.tum", "traj.txt"]  # no temp files left


def test_trajectory_plot(tmp_path: Path) -> None:
    gt = curved_trajectory(20)[:, :3, 3]
    plot_trajectory_png(tmp_path / "traj.png", gt, gt * 1.2, title="seq 09", size=400)
    with Image.open(tmp_path / "traj.png") as image:
        assert image.size == (400, 400)
        colours = {c for _, c in image.getcolors(maxcolors=1 << 16)}
    assert (220, 30, 30) in colours and (0, 0, 0) in colours
