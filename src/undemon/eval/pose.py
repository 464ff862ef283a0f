"""Odometry evaluation: snippet ATE (scale-aligned and metric), rotation error, trajectory files and plot.

Protocol (``docs/evaluation_protocol.md`` §3): the sequence is cut into n-frame snippets (n = 3
in the paper's Table 3, 5 in SfMLearner/monodepth2), every snippet expressed in the coordinates of its
first frame, ``inv(P_first)·P_j``, for the ground truth and the prediction alike. Per snippet:

* ATE (SfMLearner's ``compute_ate``): move the prediction so its first point is the GT's, scale it by the
  least-squares ``s = Σ gt·pred / Σ pred²`` (aligned, SfMLearner) or not at all (metric: stereo training
  gives scale, as UnDEMoN v1's current scripts), then ``sqrt(Σ_j ||s·pred_j - gt_j||²) / n`` — the division
  by n comes *after* the square root (so it is RMSE/√n, not an RMSE);
* RE (SfmLearner-Pytorch): mean over the snippet's frames of the angle of ``R_gt·R_predᵀ``.

Mean and (population) std over snippets are reported.

Whole sequences (:func:`sequence_metrics`): ATE / RPE of the chained trajectory after Umeyama alignment
(Sim(3) and SE(3)) through evo, and the KITTI odometry devkit's t_rel / r_rel over 100-800 m segments
(:func:`segment_errors`).

Poses here are 4x4 "pose" matrices (camera-j coordinates -> reference coordinates), the KITTI
``poses/XX.txt`` convention. The networks predict ``T_{target→source}`` point transforms (design.md), i.e.
inverse poses; :func:`window_snippet` and :func:`steps_from_windows` convert.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion
from PIL import Image, ImageDraw
from torch import Tensor

from undemon.eval.metrics import PerImageMetric
from undemon.io import atomic_open, atomic_write_text
from undemon.kitti.frames import source_offsets, target_position
from undemon.report import POSE_METRIC_NAMES

ArrayLike = Tensor | np.ndarray


def _f64(x: ArrayLike) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


# --------------------------------------------------------------------------------------------------
# Per-snippet errors
# --------------------------------------------------------------------------------------------------


def compute_ate(gt_xyz: ArrayLike, pred_xyz: ArrayLike, align_scale: bool = True) -> float:
    """Absolute trajectory error of one snippet (SfMLearner).

    Args:
        gt_xyz: ``[n, 3]`` GT camera positions.
        pred_xyz: ``[n, 3]`` predicted positions.
        align_scale: True = least-squares scale alignment (SfMLearner protocol); False = metric.

    Returns:
        ``sqrt(Σ_j ||s·(pred_j + gt_0 - pred_0) - gt_j||²) / n``.
    """
    gt, pred = _f64(gt_xyz), _f64(pred_xyz)
    if gt.shape != pred.shape or gt.dim() != 2 or gt.shape[1] != 3:
        raise ValueError(f"expected two [n, 3] arrays, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    pred = pred + (gt[0] - pred[0])
    scale = (gt * pred).sum() / (pred**2).sum() if align_scale else 1.0
    return float(((scale * pred - gt) ** 2).sum().sqrt() / gt.shape[0])


def rotation_angle(rotation: ArrayLike) -> Tensor:
    """Rotation angles (rad) of ``[..., 3, 3]`` rotation matrices, via ``atan2(sin, cos)`` (stable near 0)."""
    r = _f64(rotation)
    sin2 = torch.stack(
        [r[..., 0, 1] - r[..., 1, 0], r[..., 1, 2] - r[..., 2, 1], r[..., 0, 2] - r[..., 2, 0]], dim=-1
    ).norm(dim=-1)
    cos2 = r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0
    return torch.atan2(sin2, cos2)


def rotation_error(R_gt: ArrayLike, R_pred: ArrayLike) -> float:
    """Rotation error (rad) of one snippet: mean over its n frames of the angle of ``R_gt·R_predᵀ``.

    Args:
        R_gt, R_pred: ``[n, 3, 3]`` rotations of the snippet's frames in its first frame (the first is the
            identity for both, so it contributes 0 and the mean divides by n, as SfmLearner-Pytorch).
    """
    gt, pred = _f64(R_gt), _f64(R_pred)
    if gt.shape != pred.shape or gt.shape[-2:] != (3, 3):
        raise ValueError(f"expected two [n, 3, 3] arrays, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    return float(rotation_angle(gt @ pred.transpose(-1, -2)).mean())


# --------------------------------------------------------------------------------------------------
# Snippets
# --------------------------------------------------------------------------------------------------


def snippet_poses(poses: ArrayLike, start: int, length: int) -> Tensor:
    """``[length, 4, 4]``: poses of frames ``start … start+length-1`` in frame ``start``, ``inv(P_s)·P_j``.

    Args:
        poses: ``[N, 4, 4]`` poses in one reference frame (KITTI ``poses/XX.txt`` or a chained prediction).
    """
    p = _f64(poses)
    if start < 0 or start + length > p.shape[0]:
        raise ValueError(f"snippet {start}..{start + length - 1} is outside the {p.shape[0]} poses")
    return torch.linalg.solve(p[start], p[start : start + length])


def all_snippets(poses: ArrayLike, length: int) -> Tensor:
    """``[N - length + 1, length, 4, 4]``: every full snippet (starts ``0 … N-length``), as SfMLearner."""
    p = _f64(poses)
    if length < 2 or length > p.shape[0]:
        raise ValueError(f"snippet length must be in 2..{p.shape[0]}, got {length}")
    return torch.stack([snippet_poses(p, s, length) for s in range(p.shape[0] - length + 1)])


def window_snippet(to_frame: ArrayLike) -> Tensor:
    """Poses ``[..., n, 4, 4]`` of a window's frames in its first frame, from one PoseNet pass.

    Args:
        to_frame: ``[..., n, 4, 4]`` (leading batch dimensions allowed), entry i = ``T_{target→frame i}``
            (points in target coordinates to frame i's) for the window's frames in time order, the
            identity at the target.

    Frame i's pose in target coordinates is ``inv(T_{target→i})``, so in the first frame it is
    ``T_{target→0}·inv(T_{target→i})`` (SfMLearner's ``first_pose·inv(this_pose)``).
    """
    t = _f64(to_frame)
    return t[..., :1, :, :] @ torch.linalg.inv(t)


def window_from_sources(to_sources: ArrayLike, num_frames: int) -> Tensor:
    """``[B, n, 4, 4]`` windows in time order for :func:`window_snippet`, from ``to_sources``
    ``[B, n-1, 4, 4]`` = ``T_{target→source_i}`` in :func:`~undemon.kitti.frames.source_offsets` order
    (PoseNet's output order, and the dataset's ``gt_poses``), with the identity at the target."""
    t = _f64(to_sources)
    offsets = source_offsets(num_frames)
    if t.dim() != 4 or t.shape[1] != len(offsets) or t.shape[-2:] != (4, 4):
        raise ValueError(f"expected [B, {len(offsets)}, 4, 4] for {num_frames} frames, got {tuple(t.shape)}")
    target = target_position(num_frames)
    window = torch.eye(4, dtype=torch.float64, device=t.device).repeat(t.shape[0], num_frames, 1, 1)
    for j, offset in enumerate(offsets):
        window[:, target + offset] = t[:, j]
    return window


def steps_from_windows(windows: Sequence[ArrayLike], target_index: int) -> Tensor:
    """Consecutive motions ``[N-1, 4, 4]``, entry t = ``T_{t→t+1}``, from overlapping PoseNet windows.

    Args:
        windows: window k covers frames ``k … k+n-1`` of an N-frame sequence (``len(windows) = N - n + 1``),
            each ``[n, 4, 4]`` as :func:`window_snippet` takes.
        target_index: position of the target in a window (n = 3: 1; n = 2: 0).

    Step t is read from the window whose target is t, where ``T_{t→t+1}`` is a direct network output; the
    first and last frames, which are no window's target, use the nearest window:
    ``T_{t→t+1} = T_{c→t+1}·inv(T_{c→t})`` with c that window's target.
    """
    n = _f64(windows[0]).shape[0]
    num_poses = len(windows) + n - 1
    steps = []
    for t in range(num_poses - 1):
        k = min(max(t - target_index, 0), len(windows) - 1)
        w = _f64(windows[k])
        steps.append(w[t + 1 - k] @ torch.linalg.inv(w[t - k]))
    return torch.stack(steps)


def chain_steps(steps: ArrayLike) -> Tensor:
    """Trajectory ``[N, 4, 4]`` in frame 0 from steps ``T_{t→t+1}`` ``[N-1, 4, 4]``.

    ``P_0 = I`` and ``P_{t+1} = P_t·inv(T_{t→t+1})``: a pose maps camera coordinates to frame-0's.
    """
    s = _f64(steps)
    poses = [torch.eye(4, dtype=torch.float64)]
    for step in torch.linalg.inv(s):
        poses.append(poses[-1] @ step)
    return torch.stack(poses)


# --------------------------------------------------------------------------------------------------
# The metric
# --------------------------------------------------------------------------------------------------


class PoseMetrics(PerImageMetric):
    """Per-snippet ATE (scale-aligned and metric) and RE, with mean and std over snippets.

    ``update(gt, pred)`` takes snippets ``[B, n, 4, 4]`` already in their first frame
    (:func:`snippet_poses` / :func:`window_snippet`). ``compute`` returns ``<name>`` (mean) and
    ``<name>_std`` (population std, as ``np.std`` in SfMLearner) for ``ate_aligned``, ``ate_metric`` (m)
    and ``re`` (rad). Sums and sums of squares are the states, so DDP reduces them exactly.
    """

    names = POSE_METRIC_NAMES
    sum_squares: Tensor

    def __init__(self, keep_per_image: bool = False) -> None:
        super().__init__(keep_per_image)
        self.add_state("sum_squares", torch.zeros(len(self.names), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, gt: ArrayLike, pred: ArrayLike, index: Sequence[int] | Tensor | None = None) -> None:
        """Add snippets ``gt, pred: [B, n, 4, 4]``; ``index`` = snippet starts (default running count)."""
        gt64, pred64 = _f64(gt), _f64(pred)
        if gt64.shape != pred64.shape or gt64.dim() != 4 or gt64.shape[-2:] != (4, 4):
            raise ValueError(
                f"expected two [B, n, 4, 4] arrays, got {tuple(gt64.shape)}, {tuple(pred64.shape)}"
            )
        rows = []
        for g, p in zip(gt64, pred64, strict=True):
            values = torch.tensor(
                [
                    compute_ate(g[:, :3, 3], p[:, :3, 3], align_scale=True),
                    compute_ate(g[:, :3, 3], p[:, :3, 3], align_scale=False),
                    rotation_error(g[:, :3, :3], p[:, :3, :3]),
                ],
                dtype=torch.float64,
            )
            self.sum_squares += (values**2).to(self.sum_squares.device)
            rows.append(values)
        self.add_images(rows, index)

    def compute(self) -> dict[str, Tensor]:
        means = self.sums / self.num_images
        stds = (self.sum_squares / self.num_images - means**2).clamp(min=0).sqrt()
        out = dict(zip(self.names, means.unbind(), strict=True))
        out.update({f"{name}_std": std for name, std in zip(self.names, stds.unbind(), strict=True)})
        return out


# --------------------------------------------------------------------------------------------------
# Trajectory files (readable by evo) and a plot
# --------------------------------------------------------------------------------------------------


def rotation_to_quaternion(rotation: ArrayLike) -> tuple[float, float, float, float]:
    """Unit quaternion ``(qx, qy, qz, qw)``, ``qw >= 0``, of one ``[3, 3]`` rotation (kornia's
    ``rotation_matrix_to_quaternion``, which returns ``w, x, y, z`` with either sign)."""
    w, x, y, z = rotation_matrix_to_quaternion(_f64(rotation)[None])[0].tolist()
    sign = 1.0 if w >= 0 else -1.0
    # + 0.0 turns a -0.0 into 0.0, so the identity is written as 0 0 0 1.
    return sign * x + 0.0, sign * y + 0.0, sign * z + 0.0, sign * w + 0.0


def quaternion_to_rotation(quaternion: Sequence[float] | ArrayLike) -> Tensor:
    """``[3, 3]`` rotation of a quaternion ``(qx, qy, qz, qw)`` (the TUM order; normalised first)."""
    x, y, z, w = _f64(quaternion).tolist()
    q = torch.tensor([w, x, y, z], dtype=torch.float64)
    return quaternion_to_rotation_matrix(q / q.norm())


def write_tum_trajectory(path: str | Path, timestamps: Sequence[float] | ArrayLike, poses: ArrayLike) -> None:
    """TUM file: one line ``timestamp tx ty tz qx qy qz qw`` per pose ``[N, 4, 4]`` (written atomically)."""
    p = _f64(poses)
    stamps = [float(t) for t in (timestamps.tolist() if hasattr(timestamps, "tolist") else timestamps)]
    if len(stamps) != p.shape[0]:
        raise ValueError(f"{len(stamps)} timestamps for {p.shape[0]} poses")
    lines = [
        " ".join(
            [
                f"{stamp:.6f}",
                *(f"{v:.9g}" for v in (*pose[:3, 3].tolist(), *rotation_to_quaternion(pose[:3, :3]))),
            ]
        )
        for stamp, pose in zip(stamps, p, strict=True)
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_kitti_trajectory(path: str | Path, poses: ArrayLike) -> None:
    """KITTI odometry file: the top 3x4 of each pose ``[N, 4, 4]``, 12 numbers row-major per line."""
    p = _f64(poses)
    lines = [" ".join(f"{v:.9e}" for v in pose[:3, :].flatten().tolist()) for pose in p]
    atomic_write_text(path, "\n".join(lines) + "\n")


def _nice_step(span: float, ticks: int = 5) -> float:
    """A 1/2/5·10^k tick spacing giving about ``ticks`` intervals over ``span``."""
    raw = max(span, 1e-9) / ticks
    power = 10 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


def plot_trajectory_png(
    path: str | Path, gt_xyz: ArrayLike, pred_xyz: ArrayLike, title: str = "", size: int = 800
) -> None:
    """:func:`trajectory_image` written atomically as PNG."""
    image = trajectory_image(gt_xyz, pred_xyz, title, size)
    with atomic_open(path) as handle:
        image.save(handle, format="PNG")


def trajectory_image(gt_xyz: ArrayLike, pred_xyz: ArrayLike, title: str = "", size: int = 800) -> Image.Image:
    """Top-down plot (x to the right, z up) of the GT and predicted positions ``[N, 3]``, equal aspect,
    as a ``size x size`` RGB image (``eval.py``'s PNG, the TensorBoard image of odometry training runs).

    Drawn with PIL (no plotting dependency): axes with metre ticks, the two polylines, start markers and a
    legend.
    """
    gt, pred = _f64(gt_xyz)[:, [0, 2]], _f64(pred_xyz)[:, [0, 2]]
    both = torch.cat([gt, pred])
    lo, hi = both.min(0).values, both.max(0).values
    span = float((hi - lo).max().clamp(min=1.0))
    centre = (lo + hi) / 2
    margin_l, margin_r, margin_t, margin_b = 70, 20, 40, 50
    plot = size - max(margin_l + margin_r, margin_t + margin_b)
    scale = plot / span  # the same px/m on both axes: equal aspect

    def to_px(points: Tensor) -> list[tuple[float, float]]:
        x = margin_l + plot / 2 + (points[:, 0] - centre[0]) * scale
        y = margin_t + plot / 2 - (points[:, 1] - centre[1]) * scale
        return list(zip(x.tolist(), y.tolist(), strict=True))

    image = Image.new("RGB", (size, size), "white")
    draw = ImageDraw.Draw(image)
    x0, y0, x1, y1 = margin_l, margin_t, margin_l + plot, margin_t + plot
    draw.rectangle((x0, y0, x1, y1), outline="black")
    step = _nice_step(span)
    for axis in (0, 1):
        first = math.ceil((float(centre[axis]) - span / 2) / step) * step
        value = first
        while value <= float(centre[axis]) + span / 2 + 1e-9:
            offset = (value - float(centre[axis])) * scale
            label = f"{value:g}"
            if axis == 0:
                px = margin_l + plot / 2 + offset
                draw.line((px, y1, px, y1 + 5), fill="black")
                draw.text((px - 3 * len(label), y1 + 8), label, fill="black")
            else:
                py = margin_t + plot / 2 - offset
                draw.line((x0 - 5, py, x0, py), fill="black")
                draw.text((x0 - 10 - 6 * len(label), py - 5), label, fill="black")
            value += step
    draw.text((x0 + plot / 2 - 20, y1 + 28), "x [m]", fill="black")
    draw.text((8, y0 + plot / 2), "z [m]", fill="black")
    if title:
        draw.text((x0, 12), title, fill="black")
    for points, colour in ((gt, (0, 0, 0)), (pred, (220, 30, 30))):
        pixels = to_px(points)
        draw.line(pixels, fill=colour, width=2)
        sx, sy = pixels[0]
        draw.ellipse((sx - 4, sy - 4, sx + 4, sy + 4), outline=colour)
    legend_x, legend_y = x1 - 150, y0 + 10
    for row, (label, colour) in enumerate((("ground truth", (0, 0, 0)), ("prediction", (220, 30, 30)))):
        y = legend_y + 16 * row
        draw.line((legend_x, y + 6, legend_x + 25, y + 6), fill=colour, width=2)
        draw.text((legend_x + 32, y), label, fill="black")
    return image


# --------------------------------------------------------------------------------------------------
# Whole-sequence errors: ATE / RPE through evo, KITTI's t_rel / r_rel
# --------------------------------------------------------------------------------------------------

#: The KITTI odometry devkit's segment lengths (m) and the step between segment start frames.
KITTI_SEGMENT_LENGTHS: tuple[float, ...] = tuple(100.0 * k for k in range(1, 9))
KITTI_SEGMENT_STEP = 10


def evo_missing_reason() -> str | None:
    """Why the whole-sequence metrics cannot run here (``evo`` not installed), or ``None``."""
    if importlib.util.find_spec("evo") is None:
        return "needs the optional evo package: pip install 'undemon[odometry]'"
    return None


def path_distances(poses: ArrayLike) -> np.ndarray:
    """Distance travelled from frame 0 to each frame ``[N]`` (the devkit's ``trajectoryDistances``)."""
    xyz = _f64(poses)[:, :3, 3].numpy()
    steps = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_errors(
    gt_poses: ArrayLike,
    pred_poses: ArrayLike,
    lengths: Sequence[float] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_SEGMENT_STEP,
) -> np.ndarray:
    """Per-segment errors of the KITTI odometry devkit (``calcSequenceErrors``), ``[M, 3]`` rows
    ``(length, t_err / length, r_err / length)`` in (m, 1, rad/m).

    A segment starts at every ``step``-th frame and ends at the first frame whose GT path distance exceeds
    the start's by more than ``length``; segments that would run past the end are left out. Its error is
    ``E = inv(inv(P_first)·P_last) · inv(G_first)·G_last`` (prediction P, ground truth G): the translation
    error is ``|t(E)|``, the rotation error the angle ``acos((trace(R(E)) - 1) / 2)``, both divided by the
    nominal ``length`` as the devkit does.

    Args:
        gt_poses, pred_poses: ``[N, 4, 4]`` poses (camera -> reference, KITTI ``poses/XX.txt``).
    """
    gt, pred = _f64(gt_poses), _f64(pred_poses)
    if gt.shape != pred.shape or gt.dim() != 3 or gt.shape[-2:] != (4, 4):
        raise ValueError(f"expected two [N, 4, 4] arrays, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    dist = path_distances(gt)
    rows = []
    for first in range(0, len(dist), step):
        for length in lengths:
            beyond = np.nonzero(dist[first:] > dist[first] + length)[0]
            if not len(beyond):
                continue
            last = first + int(beyond[0])
            delta_gt = torch.linalg.solve(gt[first], gt[last])
            delta_pred = torch.linalg.solve(pred[first], pred[last])
            error = torch.linalg.solve(delta_pred, delta_gt)
            cos = float((error[0, 0] + error[1, 1] + error[2, 2] - 1.0) / 2.0)
            r_err = math.acos(max(min(cos, 1.0), -1.0))
            t_err = float(error[:3, 3].norm())
            rows.append((float(length), t_err / length, r_err / length))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def kitti_relative_errors(
    gt_poses: ArrayLike,
    pred_poses: ArrayLike,
    lengths: Sequence[float] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_SEGMENT_STEP,
) -> tuple[float | None, float | None, int]:
    """KITTI odometry ``(t_rel %, r_rel deg/100 m, number of segments)``: the means over every segment of
    :func:`segment_errors` (all lengths pooled, as the devkit's averages), times 100 and
    ``100·180/π``. ``None`` when the sequence is shorter than the shortest segment."""
    errors = segment_errors(gt_poses, pred_poses, lengths, step)
    if not len(errors):
        return None, None, 0
    return (
        float(errors[:, 1].mean() * 100.0),
        float(errors[:, 2].mean() * 180.0 / math.pi * 100.0),
        len(errors),
    )


def _evo_trajectory(poses: Tensor, timestamps: np.ndarray) -> Any:
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(
        poses_se3=list(poses.numpy()), timestamps=np.asarray(timestamps, dtype=np.float64)
    )


def sequence_metrics(
    gt_poses: ArrayLike,
    pred_poses: ArrayLike,
    timestamps: Sequence[float] | np.ndarray | None = None,
    lengths: Sequence[float] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_SEGMENT_STEP,
) -> dict[str, float | None]:
    """Whole-sequence errors of a predicted trajectory (:data:`~undemon.report.SEQUENCE_METRIC_NAMES`).

    * ``ate``: RMSE of the positions after Umeyama's Sim(3) alignment (rotation, translation and scale:
      the monocular convention; evo's ``align(correct_scale=True)``), m; ``scale`` is that alignment's
      scale factor;
    * ``ate_se3``: the same after a rigid SE(3) alignment (the metric scale a stereo-trained model has), m;
    * ``rpe_trans`` (m), ``rpe_rot`` (deg): RMSE of the relative pose error between consecutive frames
      (evo's RPE, delta 1 frame) of the Sim(3)-aligned trajectory;
    * ``t_rel`` (%), ``r_rel`` (deg/100 m): the KITTI odometry errors (:func:`kitti_relative_errors`) of
      the trajectory as predicted; ``t_rel_scaled``: t_rel after the Sim(3) scale (rotations and rigid
      motions cancel in the segment errors, the scale does not);
    * ``length``: the GT path length (m); ``segments``: how many segments t_rel / r_rel average.

    The Sim(3) / SE(3) values are ``None`` when Umeyama's alignment is undefined (positions on one
    line); t_rel / r_rel are ``None`` when the path is shorter than the shortest segment length.

    Args:
        gt_poses, pred_poses: ``[N, 4, 4]`` poses (camera -> reference), frame-aligned.
        timestamps: ``[N]`` seconds (default ``0, 0.1, ...``: KITTI's 10 Hz).
    """
    from evo.core import metrics
    from evo.core.geometry import GeometryException

    gt, pred = _f64(gt_poses), _f64(pred_poses)
    if gt.shape != pred.shape or gt.dim() != 3 or gt.shape[0] < 2:
        raise ValueError(f"expected two [N >= 2, 4, 4] arrays, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    stamps = np.arange(gt.shape[0]) / 10.0 if timestamps is None else np.asarray(timestamps, dtype=np.float64)
    t_rel, r_rel, count = kitti_relative_errors(gt, pred, lengths, step)
    out: dict[str, float | None] = dict.fromkeys(
        ("ate", "ate_se3", "rpe_trans", "rpe_rot", "t_rel_scaled", "scale"), None
    )
    out.update(t_rel=t_rel, r_rel=r_rel, length=float(path_distances(gt)[-1]), segments=float(count))
    reference = _evo_trajectory(gt, stamps)
    try:
        sim3 = _evo_trajectory(pred, stamps)
        _, _, scale = sim3.align(reference, correct_scale=True)
        se3 = _evo_trajectory(pred, stamps)
        se3.align(reference, correct_scale=False)
    except GeometryException:  # degenerate covariance: the positions lie on a line (or a point)
        return out

    def statistic(metric: Any, estimate: Any) -> float:
        metric.process_data((reference, estimate))
        return float(metric.get_statistic(metrics.StatisticsType.rmse))

    relation = metrics.PoseRelation
    out["ate"] = statistic(metrics.APE(relation.translation_part), sim3)
    out["ate_se3"] = statistic(metrics.APE(relation.translation_part), se3)
    out["rpe_trans"] = statistic(metrics.RPE(relation.translation_part, delta=1, all_pairs=False), sim3)
    out["rpe_rot"] = statistic(metrics.RPE(relation.rotation_angle_deg, delta=1, all_pairs=False), sim3)
    out["scale"] = float(scale)
    scaled = pred.clone()
    scaled[:, :3, 3] *= float(scale)
    out["t_rel_scaled"] = kitti_relative_errors(gt, scaled, lengths, step)[0]
    return out
