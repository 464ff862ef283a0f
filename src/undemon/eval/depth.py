"""Eigen-split depth evaluation: ground truth from Velodyne scans, crops, depth errors, flip post-processing.

Follows the monodepth (MD1) protocol that UnDEMoN's published numbers use, see
`shared/reference/evaluation_protocol.md` §1 (section numbers below refer to it):

1. the left disparity (fraction of width, model resolution) is resized bilinearly to the GT size and
   multiplied by the GT width, then turned into depth with the calibration's focal and baseline (§1.4-1.5);
2. the whole predicted depth map is clamped to [min_depth, max_depth] (§1.3);
3. valid pixels = gt > min_depth, gt < max_depth, inside the Garg crop of *that image's own size* (§1.2);
4. the seven errors are computed per image and averaged over images, not pooled over pixels (§1.7).

Per-image median scaling (monodepth2/SfMLearner, for monocular models) is an option, off by default.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from undemon.data.kitti import SplitEntry, load_raw_calib, load_velodyne, read_uint16_png
from undemon.errors import DataError
from undemon.io import atomic_open

METRIC_NAMES: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")

# (top, bottom, left, right) as fractions of (H, H, W, W) (§1.2). The constants are the reference's own
# float literals: recomputing "nicer" fractions changes the truncated boxes (e.g. 366 vs 367 rows).
_CROP_FRACTIONS: dict[str, tuple[float, float, float, float]] = {
    "garg": (0.40810811, 0.99189189, 0.03594771, 0.96405229),
    "eigen": (0.3324324, 0.91351351, 0.0359477, 0.96405229),
}
CROPS: tuple[str, ...] = ("garg", "eigen", "none")
GT_MODES: tuple[str, ...] = ("lidar_x", "camera_z", "dense")

# Bump when the ground-truth recipe changes, so that cached ground truth is regenerated.
_GT_CACHE_VERSION = "1"


# --------------------------------------------------------------------------------------------------
# Crops and errors
# --------------------------------------------------------------------------------------------------


def crop_box(height: int, width: int, crop: str) -> tuple[int, int, int, int]:
    """Evaluation crop ``(top, bottom, left, right)``: rows ``[top, bottom)``, columns ``[left, right)``.

    The fractions are multiplied by the image's own size and truncated towards zero, as the reference's
    ``astype(np.int32)`` does. ``crop="none"`` is the whole image.
    """
    if crop == "none":
        return 0, height, 0, width
    if crop not in _CROP_FRACTIONS:
        raise ValueError(f"crop must be one of {CROPS}, got {crop!r}")
    top, bottom, left, right = _CROP_FRACTIONS[crop]
    return int(top * height), int(bottom * height), int(left * width), int(right * width)


def crop_mask(height: int, width: int, crop: str, device: torch.device | None = None) -> Tensor:
    """Boolean mask ``[H, W]``, True inside :func:`crop_box`."""
    top, bottom, left, right = crop_box(height, width, crop)
    mask = torch.zeros(height, width, dtype=torch.bool, device=device)
    mask[top:bottom, left:right] = True
    return mask


def error_vector(gt: Tensor, pred: Tensor) -> Tensor:
    """The seven errors of :data:`METRIC_NAMES` as one float64 vector ``[7]``; ``gt, pred: [N] > 0``."""
    gt = gt.double()
    pred = pred.double()
    thresh = torch.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return torch.stack(
        [
            (diff.abs() / gt).mean(),
            (diff**2 / gt).mean(),
            (diff**2).mean().sqrt(),
            ((gt.log() - pred.log()) ** 2).mean().sqrt(),
            (thresh < 1.25).double().mean(),
            (thresh < 1.25**2).double().mean(),
            (thresh < 1.25**3).double().mean(),
        ]
    )


def compute_depth_errors(gt: Tensor, pred: Tensor) -> dict[str, Tensor]:
    """Depth errors of one image (§1.7) on its valid pixels.

    Args:
        gt: ``[N]`` ground-truth depths in metres, all > 0.
        pred: ``[N]`` predicted depths in metres, all > 0.

    Returns:
        ``abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3`` as 0-d float64 tensors (natural log; ``a_k`` is the
        fraction of pixels with ``max(gt/pred, pred/gt) < 1.25**k``).
    """
    if gt.shape != pred.shape or gt.dim() != 1 or gt.numel() == 0:
        raise ValueError(f"expected two non-empty [N] tensors, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    return dict(zip(METRIC_NAMES, error_vector(gt, pred).unbind(), strict=True))


# --------------------------------------------------------------------------------------------------
# Predictions -> depth at GT resolution
# --------------------------------------------------------------------------------------------------


def resize_disparity(disp: Tensor, gt_shape: tuple[int, int]) -> Tensor:
    """Bilinear resize of a disparity map ``[h, w]`` to ``gt_shape = (H, W)``, values unchanged.

    ``align_corners=False`` is what cv2's ``INTER_LINEAR`` (used by the reference) computes: pixel centres
    at half-integers. No antialiasing, like cv2.
    """
    return F.interpolate(disp[None, None], size=gt_shape, mode="bilinear", align_corners=False)[0, 0]


def disparity_to_depth_at_gt(
    disp: Tensor, gt_shape: tuple[int, int], focal: float, baseline: float
) -> Tensor:
    """Depth ``[H, W]`` in metres at GT resolution from a disparity predicted at model resolution.

    Args:
        disp: ``[h, w]`` left disparity as a fraction of the image width (model resolution).
        gt_shape: ``(H, W)`` of the ground truth.
        focal: focal length in pixels at GT resolution (``P_rect_02[0, 0]``).
        baseline: stereo baseline in metres.

    The *disparity* is resized (not the depth), then multiplied by the GT width to get GT pixels (§1.4).
    A zero disparity gives an infinite depth which, as in MD1's Eigen path, is set to 0 — the later clamp
    then lifts it to ``min_depth``, counting it as a maximal error rather than hiding it.
    """
    disp_px = resize_disparity(disp, gt_shape) * gt_shape[1]
    depth = focal * baseline / disp_px
    return torch.where(torch.isinf(depth), torch.zeros_like(depth), depth)


def post_process_disparity(disp: Tensor, disp_of_flipped_input: Tensor) -> Tensor:
    """MD1 flip post-processing (§1.8) at model resolution.

    Args:
        disp: ``[B, H, W]`` left disparity predicted on the input images.
        disp_of_flipped_input: ``[B, H, W]`` left disparity predicted on the horizontally flipped input
            images, **as the network returned it** (not flipped back: this function flips it back).

    Returns:
        ``[B, H, W]``: the flipped-back prediction in the left 5 % of columns, the original in the right
        5 %, the plain average in the middle, with 5 %-wide linear blends between them. The image borders
        are where one of the two predictions has no stereo evidence (the occluded strip), so each side
        takes the prediction whose view saw it.
    """
    if disp.shape != disp_of_flipped_input.shape or disp.dim() != 3:
        raise ValueError(
            f"expected two [B, H, W] tensors, got {tuple(disp.shape)}"
            f" and {tuple(disp_of_flipped_input.shape)}"
        )
    flipped_back = disp_of_flipped_input.flip(-1)
    mean = 0.5 * (disp + flipped_back)
    x = torch.linspace(0.0, 1.0, disp.shape[-1], dtype=torch.float64, device=disp.device)
    left_ramp = (1.0 - (20.0 * (x - 0.05)).clamp(0.0, 1.0)).to(disp.dtype)
    right_ramp = left_ramp.flip(0)
    return right_ramp * disp + left_ramp * flipped_back + (1.0 - left_ramp - right_ramp) * mean


# --------------------------------------------------------------------------------------------------
# The metric
# --------------------------------------------------------------------------------------------------


def as_image_list(maps: Sequence[Tensor] | Tensor, name: str) -> list[Tensor]:
    """A batch ``[B, H, W]`` or a list of ``[H_i, W_i]`` maps as a list of ``[H_i, W_i]`` maps."""
    if isinstance(maps, Tensor):
        if maps.dim() != 3:
            raise ValueError(f"{name}: expected [B, H, W] or a list of [H, W], got shape {tuple(maps.shape)}")
        return list(maps.unbind(0))
    return list(maps)


class PerImageMetric(Metric):
    """Base of the metrics that average per-image values over images (the reference protocols).

    Subclasses name their values in :attr:`names` and call :meth:`add_images` with one ``[len(names)]``
    float64 vector per image, or None for an image without a valid pixel: such an image has no defined
    error, so it is left out of the means but counted (:meth:`counts`) and given NaN in :meth:`per_image`.

    States are sums reduced with ``sum`` and per-image rows with ``cat``, so a DDP result equals the
    single-process one.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False
    names: tuple[str, ...] = ()

    sums: Tensor
    num_images: Tensor
    num_skipped: Tensor
    row_index: list[Tensor]
    row_values: list[Tensor]

    def __init__(self, keep_per_image: bool = False) -> None:
        super().__init__()
        self.keep_per_image = keep_per_image
        # float64 sums: hundreds of per-image means must add up without drift to match numpy references.
        self.add_state("sums", torch.zeros(len(self.names), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("num_images", torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("num_skipped", torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        if keep_per_image:
            self.add_state("row_index", [], dist_reduce_fx="cat")
            self.add_state("row_values", [], dist_reduce_fx="cat")

    def add_images(self, errors: Sequence[Tensor | None], index: Sequence[int] | Tensor | None) -> None:
        """Accumulate per-image vectors; ``index`` = split positions, default the running local count."""
        if index is None:
            start = int(self.num_images + self.num_skipped)
            index = range(start, start + len(errors))
        indices = [int(i) for i in index]
        if len(indices) != len(errors):
            raise ValueError(f"{len(indices)} indices for {len(errors)} images")
        for vector in errors:
            if vector is None:
                self.num_skipped += 1
            else:
                self.sums += vector.to(self.sums.device)
                self.num_images += 1
        if self.keep_per_image and errors:
            nan = torch.full((len(self.names),), float("nan"), dtype=torch.float64)
            rows = [nan if vector is None else vector.cpu() for vector in errors]
            self.row_index.append(torch.tensor(indices, dtype=torch.int64, device=self.sums.device))
            self.row_values.append(torch.stack(rows).to(self.sums.device))

    def compute(self) -> dict[str, Tensor]:
        """Mean over the evaluated images of each per-image value (NaN when none was evaluated)."""
        return dict(zip(self.names, (self.sums / self.num_images).unbind(), strict=True))

    def counts(self) -> dict[str, int]:
        """``{"num_images": evaluated, "num_skipped": without any valid pixel}`` over all processes."""
        with self.sync_context():
            return {"num_images": int(self.num_images), "num_skipped": int(self.num_skipped)}

    def per_image(self) -> list[dict[str, float | int]]:
        """One row per image, sorted by split index: ``{"index": i, <name>: value, …}`` (NaN if skipped)."""
        if not self.keep_per_image:
            raise RuntimeError(f"{type(self).__name__}(keep_per_image=True) is needed for per-image rows")
        with self.sync_context():
            # A list of batches locally, one concatenated tensor after a DDP sync.
            if isinstance(self.row_index, list) and not self.row_index:
                return []
            index = dim_zero_cat(self.row_index).cpu()
            values = dim_zero_cat(self.row_values).cpu()
        return [
            {"index": int(index[i]), **dict(zip(self.names, values[i].tolist(), strict=True))}
            for i in torch.argsort(index).tolist()
        ]


class DepthMetrics(PerImageMetric):
    """Per-image depth errors averaged over images (the Eigen-split numbers of the paper's Table 1).

    ``update`` takes predicted and ground-truth depth maps at GT resolution (use
    :func:`disparity_to_depth_at_gt` first). Per image, in MD1's order: the predicted depth is clamped to
    ``[min_depth, max_depth]``; valid pixels are ``min_depth < gt < max_depth`` inside the crop; the seven
    errors are computed on them. ``max_depth=50`` gives the "cap 50 m" rows: both the GT mask and the
    clamp move (§1.3).

    With ``median_scaling`` (monocular models; never for UnDEMoN) each image's masked prediction is first
    multiplied by ``median(gt) / median(pred)`` and clamped afterwards, monodepth2's order.

    Images without a valid pixel are skipped and counted, see :class:`PerImageMetric`.
    """

    names = METRIC_NAMES

    def __init__(
        self,
        crop: str = "garg",
        min_depth: float = 1e-3,
        max_depth: float = 80.0,
        median_scaling: bool = False,
        keep_per_image: bool = False,
    ) -> None:
        super().__init__(keep_per_image)
        if crop not in CROPS:
            raise ValueError(f"crop must be one of {CROPS}, got {crop!r}")
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth} and {max_depth}")
        self.crop = crop
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.median_scaling = median_scaling

    def image_errors(self, pred_depth: Tensor, gt_depth: Tensor) -> Tensor | None:
        """Errors ``[7]`` (float64) of one image ``[H, W]`` under this metric's settings; None if no pixel
        is valid."""
        if pred_depth.shape != gt_depth.shape:
            raise ValueError(
                f"prediction {tuple(pred_depth.shape)} and ground truth {tuple(gt_depth.shape)}"
                " differ in size"
            )
        mask = (gt_depth > self.min_depth) & (gt_depth < self.max_depth)
        mask &= crop_mask(gt_depth.shape[0], gt_depth.shape[1], self.crop, device=gt_depth.device)
        if not bool(mask.any()):
            return None
        gt = gt_depth[mask].double()
        pred = pred_depth[mask].double()
        if self.median_scaling:
            # torch.quantile interpolates like np.median (torch.median returns the lower middle value).
            pred = pred * (torch.quantile(gt, 0.5) / torch.quantile(pred, 0.5))
        # Clamping the selected pixels equals MD1's clamp of the whole map before masking.
        return error_vector(gt, pred.clamp(self.min_depth, self.max_depth))

    def update(
        self,
        pred_depth: Sequence[Tensor] | Tensor,
        gt_depth: Sequence[Tensor] | Tensor,
        index: Sequence[int] | Tensor | None = None,
    ) -> None:
        """Add a batch.

        Args:
            pred_depth: ``[B, H, W]`` or a list of ``[H_i, W_i]`` predicted depths (metres) at GT resolution.
            gt_depth: the same shapes, ground-truth depth, 0 where there is none.
            index: position of each image in its split (for :meth:`per_image`); by default the running
                count of images this process has seen.
        """
        preds = as_image_list(pred_depth, "pred_depth")
        gts = as_image_list(gt_depth, "gt_depth")
        if len(preds) != len(gts):
            raise ValueError(f"{len(preds)} predictions for {len(gts)} ground-truth maps")
        self.add_images([self.image_errors(p, g) for p, g in zip(preds, gts, strict=True)], index)


# --------------------------------------------------------------------------------------------------
# Ground truth from the raw KITTI tree
# --------------------------------------------------------------------------------------------------


def generate_depth_map(
    calib_dir: str | Path,
    velo_path: str | Path,
    cam: int = 2,
    vel_depth: bool = True,
    image_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Sparse ground-truth depth ``[H, W]`` (float32, 0 = none) from one Velodyne scan (§1.1).

    Args:
        calib_dir: the date folder holding ``calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt``.
        velo_path: ``velodyne_points/data/%010d.bin`` (float32 x, y, z, reflectance).
        cam: rectified camera to project into (2 = left colour, 3 = right colour).
        vel_depth: True (the reference's default, used for every published table) stores the LiDAR x
            coordinate, i.e. depth measured from the LiDAR, ≈0.27 m further than the camera; False stores
            the camera depth (third row of ``P_rect·R_rect·Tr``).
        image_shape: ``(H, W)``; by default ``S_rect_02`` reversed (as monodepth2; equals the image_02
            size that MD1 reads from the image file).

    Recipe: points with LiDAR x >= 0; pixel = ``round(u) - 1``, ``round(v) - 1`` (numpy's round-half-even,
    as the reference; the -1 reproduces KITTI's 1-based devkit); points inside the image; several points
    on one pixel keep the smallest depth; negative depths become 0. The reference finds duplicates via the
    linear index ``row·(W-1) + col - 1``, which also merges pixel ``(r, 0)`` with ``(r-1, W-1)``; we take
    the true per-pixel minimum. The two differ only in the first and last columns, which both crops
    exclude, so cropped metrics are identical.
    """
    calib = load_raw_calib(calib_dir)
    if calib.Tr_velo_to_cam is None:
        raise DataError(Path(calib_dir) / "calib_velo_to_cam.txt", "LiDAR calibration not found")
    velo_to_image = calib.projection(cam) @ calib.R_rect_00 @ calib.Tr_velo_to_cam
    if image_shape is None:
        if calib.image_size is None:
            raise DataError(calib.path, "no S_rect_02 to take the image size from")
        image_shape = calib.image_size
    height, width = image_shape

    points = np.asarray(load_velodyne(velo_path), dtype=np.float64)
    points = points[points[:, 0] >= 0]
    # einsum rather than a BLAS matmul: a 3x4 product over 1e5 points is memory-bound, and BLAS threads
    # only add overhead (10x slower on a busy 2-core machine).
    projected = np.einsum("ij,nj->ni", velo_to_image[:, :3], points[:, :3]) + velo_to_image[:, 3]
    u = np.round(projected[:, 0] / projected[:, 2]) - 1
    v = np.round(projected[:, 1] / projected[:, 2]) - 1
    depth = points[:, 0] if vel_depth else projected[:, 2]
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)

    depth_map = np.full((height, width), np.inf)
    np.minimum.at(depth_map, (v[inside].astype(np.int64), u[inside].astype(np.int64)), depth[inside])
    depth_map[np.isinf(depth_map) | (depth_map < 0)] = 0.0
    return depth_map.astype(np.float32)


@dataclass(frozen=True)
class GtLocation:
    """Where one raw-split frame's ground truth lives (no image is read to build it)."""

    calib_dir: Path
    velo_path: Path
    dense_path: Path
    cam: int = 2

    @classmethod
    def from_entry(cls, raw_root: str | Path, entry: SplitEntry) -> GtLocation:
        """For a raw split line ``<date>/<drive>_sync <frame> <l|r>`` of a tree rooted at ``raw_root``."""
        if entry.kind != "raw":
            raise ValueError(f"ground truth from LiDAR needs a raw split entry, got a {entry.kind} entry")
        drive = Path(raw_root) / entry.folder
        return cls(
            calib_dir=drive.parent,
            velo_path=drive / "velodyne_points" / "data" / f"{entry.frame:010d}.bin",
            dense_path=drive
            / "proj_depth"
            / "groundtruth"
            / f"image_0{entry.cam}"
            / f"{entry.frame:010d}.png",
            cam=entry.cam,
        )


def ground_truth_depth(source: GtLocation, gt_mode: str = "lidar_x") -> np.ndarray:
    """GT depth ``[H, W]`` float32 of one frame: ``lidar_x`` (reference protocol), ``camera_z`` (same scan,
    camera depth) or ``dense`` (depth-benchmark PNG)."""
    if gt_mode == "lidar_x":
        return generate_depth_map(source.calib_dir, source.velo_path, cam=source.cam, vel_depth=True)
    if gt_mode == "camera_z":
        return generate_depth_map(source.calib_dir, source.velo_path, cam=source.cam, vel_depth=False)
    if gt_mode == "dense":
        return read_uint16_png(source.dense_path)
    raise ValueError(f"gt_mode must be one of {GT_MODES}, got {gt_mode!r}")


def save_gt_depths(path: str | Path, depths: Sequence[np.ndarray]) -> None:
    """Write ground-truth maps of possibly different sizes to ``path`` atomically.

    Same layout as monodepth2's ``gt_depths.npz``: key ``data``, an object array of float32 maps (shapes
    differ per date, and numpy no longer builds ragged arrays implicitly).
    """
    ragged = np.empty(len(depths), dtype=object)
    for i, depth in enumerate(depths):
        ragged[i] = np.asarray(depth, dtype=np.float32)
    with atomic_open(path) as handle:
        np.savez_compressed(handle, data=ragged)


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read a file written by :func:`save_gt_depths` (or monodepth2's ``gt_depths.npz``).

    ``allow_pickle`` is required for the object array; only load files you (or this tool) produced.
    """
    try:
        with np.load(path, allow_pickle=True, fix_imports=True, encoding="latin1") as archive:
            data = archive["data"]
    except (OSError, ValueError, KeyError, EOFError) as err:
        raise DataError(path, f"not a ground-truth depth archive with key 'data' ({err})") from err
    return [np.asarray(depth, dtype=np.float32) for depth in data]


def export_gt_depths(
    sources: Iterable[GtLocation], out_path: str | Path, gt_mode: str = "lidar_x"
) -> list[np.ndarray]:
    """Compute the ground truth of every source (in order) and save it to ``out_path``; returns it."""
    depths = [ground_truth_depth(source, gt_mode) for source in sources]
    save_gt_depths(out_path, depths)
    return depths


def gt_cache_path(cache_dir: str | Path, split_file: str | Path, data_root: str | Path, gt_mode: str) -> Path:
    """Cache file for one (split file content, data root, GT mode): editing the split, pointing at another
    tree or changing the mode gives another file, so stale ground truth is never reused."""
    digest = hashlib.sha256()
    digest.update(Path(split_file).read_bytes())
    for part in (str(Path(data_root).resolve()), gt_mode, _GT_CACHE_VERSION):
        digest.update(b"\0" + part.encode())
    return Path(cache_dir) / f"gt_depths_{Path(split_file).stem}_{gt_mode}_{digest.hexdigest()[:16]}.npz"


def cached_gt_depths(sources: Sequence[GtLocation], cache_path: str | Path, gt_mode: str) -> list[np.ndarray]:
    """Ground truth from ``cache_path`` if present, else computed with :func:`export_gt_depths` there."""
    cache_path = Path(cache_path)
    if cache_path.is_file():
        depths = load_gt_depths(cache_path)
        if len(depths) == len(sources):
            return depths
    return export_gt_depths(sources, cache_path, gt_mode)


# --------------------------------------------------------------------------------------------------
# "Train set mean" baseline (Table 1, first row)
# --------------------------------------------------------------------------------------------------


def train_set_mean_depth(
    gt_depths: Iterable[Tensor], min_depth: float = 1e-3, max_depth: float = 80.0
) -> Tensor:
    """Per-pixel mean ``[H, W]`` of the valid training ground truth (the paper's "train set mean" row).

    Args:
        gt_depths: training GT maps ``[H, W]``, all the same size (0 = none).
        min_depth, max_depth: a pixel counts where ``min_depth < gt < max_depth``, as in evaluation.

    Pixels never valid (sparse LiDAR leaves holes, sky has none) get the mean of all valid values, so the
    baseline predicts a finite depth everywhere. Evaluate it on other sizes with :func:`resize_mean_depth`.
    """
    total: Tensor | None = None
    count: Tensor | None = None
    for gt in gt_depths:
        gt = gt.double()
        valid = (gt > min_depth) & (gt < max_depth)
        if total is None or count is None:
            total = torch.zeros_like(gt)
            count = torch.zeros_like(gt)
        elif gt.shape != total.shape:
            raise ValueError(
                f"all ground-truth maps must share one size, got {tuple(gt.shape)} and {tuple(total.shape)}"
            )
        total += torch.where(valid, gt, torch.zeros_like(gt))
        count += valid.double()
    if total is None or count is None or not bool((count > 0).any()):
        raise ValueError("no valid ground-truth pixel to average")
    global_mean = total.sum() / count.sum()
    return torch.where(count > 0, total / count.clamp(min=1), global_mean).float()


def resize_mean_depth(mean_depth: Tensor, gt_shape: tuple[int, int]) -> Tensor:
    """The baseline map ``[h, w]`` resized bilinearly (``align_corners=False``) to ``gt_shape = (H, W)``."""
    return F.interpolate(mean_depth[None, None], size=gt_shape, mode="bilinear", align_corners=False)[0, 0]
