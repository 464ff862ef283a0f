"""Eigen-split evaluation cost: LiDAR ground-truth generation + depth metrics for 697 frames.

What is measured (``eval`` section of ``benchmarks/results.json``), on the ``bench_eigen`` synthetic
world (697 test frames in the KITTI raw layout, Velodyne scans + calibration):

* ``gt_seconds``: :func:`undemon.kitti.lidar.generate_depth_map` for every test frame (reads the scan and
  the date's calibration, projects, keeps the minimum depth per pixel) — what the test loader does per
  sample with ``gt_source=lidar_x``.
* ``eval_seconds``: given the model's disparities (the model pass itself is excluded, as the issue
  asks), :func:`~undemon.inference.disparity_to_depth_at_gt` + :class:`~undemon.eval.metrics.DepthMetrics`
  ``update`` for every frame and one ``compute`` — what ``UnDEMoN._eval_step`` and
  ``on_test_epoch_end`` do.
* ``eigen_eval_seconds = gt_seconds + eval_seconds`` (issue target: ≤ 20 s on 2 cores).
* ``gt_cache``: writing the GT of all frames with ``export_gt_depths`` and reading it back with
  ``load_gt_depths`` (the cached path of later evaluations).
* ``kitti_scale``: the same per-frame GT + metric cost on scans and images of real KITTI's size
  (~120k points, 375x1242) written by hand with the synthetic module's writers, scaled to 697 frames:
  the synthetic world's images are ~9x smaller than KITTI's, so its figure alone would flatter us.
* ``prototype``: a faster GT generator (calibration parsed once per date, the 3x4 projection applied
  to the xyz columns without building homogeneous coordinates, only in-image points kept before the
  minimum-depth scatter), checked to produce identical maps.

Peak memory: the child's peak RSS, and the ``tracemalloc`` peak of one frame's GT generation (numpy
allocations are traced).

    python benchmarks/bench_eval.py [--quick] [--json out.json]
"""

from __future__ import annotations

import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

#: Model resolution of the predictions fed to the evaluation (the paper's 256x512).
PRED_SIZE = (256, 512)
#: Distinct prediction maps cycled over the frames (697 maps at 256x512 would hold 365 MB for nothing).
DISTINCT_PREDICTIONS = 16


def _sources(raw_root: Path, split: Path, limit: int | None = None) -> list[Any]:
    from undemon.kitti.lidar import GtLocation
    from undemon.kitti.splits import parse_split_file

    entries = parse_split_file(split)
    if limit is not None:
        entries = entries[:limit]
    return [GtLocation.from_entry(raw_root, e) for e in entries]


def _predictions(height: int, width: int) -> list[Any]:
    """Smooth positive disparities (fraction of width) standing in for the model's outputs."""
    import torch
    import torch.nn.functional as F

    torch.manual_seed(0)
    coarse = 0.01 + 0.05 * torch.rand(DISTINCT_PREDICTIONS, 1, height // 16, width // 16)
    return list(F.interpolate(coarse, size=(height, width), mode="bilinear", align_corners=False)[:, 0])


def generate_gt(sources: list[Any]) -> tuple[float, list[Any]]:
    """Seconds and maps of :func:`generate_depth_map` over ``sources`` (the project's recipe)."""
    from undemon.kitti.lidar import ground_truth_depth

    started = time.perf_counter()
    maps = [ground_truth_depth(s, "lidar_x") for s in sources]
    return time.perf_counter() - started, maps


def evaluate(
    gts: list[Any], focal: list[float], baseline: list[float], preds: list[Any]
) -> tuple[float, Any]:
    """Seconds and metric values of the model's evaluation path over all frames."""
    import torch

    from undemon.eval.metrics import DepthMetrics
    from undemon.inference import disparity_to_depth_at_gt

    started = time.perf_counter()
    metric = DepthMetrics(crop="garg", min_depth=1e-3, max_depth=80.0)
    for i, gt in enumerate(gts):
        gt_t = torch.from_numpy(gt)
        depth = disparity_to_depth_at_gt(preds[i % len(preds)], tuple(gt_t.shape), focal[i], baseline[i])
        metric.update([depth], [gt_t])
    values = {k: float(v) for k, v in metric.compute().items()}
    return time.perf_counter() - started, values


# ------------------------------------------------------------------------------------- prototype
class FastDepthMaps:
    """Prototype of a faster ``generate_depth_map`` with the same output.

    * the calibration of a date is parsed once (the project re-reads both text files per frame);
    * only the three coordinate columns of the points in front are converted to float64 (the project
      converts the whole ``N,4`` scan, then filters);
    * the scatter writes into a flat ``H·W`` map with ``np.minimum.at`` on linear indices (one index
      array instead of a row/column pair).
    """

    def __init__(self) -> None:
        self._matrices: dict[Path, tuple[Any, tuple[int, int]]] = {}

    def _matrix(self, calib_dir: Path, cam: int) -> tuple[Any, tuple[int, int]]:
        from undemon.kitti.calib import load_raw_calib

        key = Path(calib_dir) / str(cam)
        if key not in self._matrices:
            calib = load_raw_calib(calib_dir)
            assert calib.Tr_velo_to_cam is not None and calib.image_size is not None
            matrix = calib.projection(cam) @ calib.R_rect_00 @ calib.Tr_velo_to_cam
            self._matrices[key] = (matrix, calib.image_size)
        return self._matrices[key]

    def __call__(self, calib_dir: Path, velo_path: Path, cam: int = 2) -> Any:
        import numpy as np

        from undemon.kitti.files import load_velodyne

        matrix, (height, width) = self._matrix(calib_dir, cam)
        points = load_velodyne(velo_path)
        points = points[points[:, 0] >= 0, :3].astype(np.float64)
        # The same einsum as the project (bit-identical coordinates); BLAS threads only slow it down.
        projected = np.einsum("ij,nj->ni", matrix[:, :3], points) + matrix[:, 3]
        u = np.round(projected[:, 0] / projected[:, 2]) - 1
        v = np.round(projected[:, 1] / projected[:, 2]) - 1
        inside = (u >= 0) & (v >= 0) & (u < width) & (v < height)
        flat = np.full(height * width, np.inf)
        index = v[inside].astype(np.int64) * width + u[inside].astype(np.int64)
        np.minimum.at(flat, index, points[inside, 0])
        flat[np.isinf(flat) | (flat < 0)] = 0.0
        return flat.reshape(height, width).astype(np.float32)


def fast_evaluate(
    gts: list[Any], focal: list[float], baseline: list[float], preds: list[Any]
) -> tuple[float, Any]:
    """Prototype of a cheaper ``DepthMetrics.image_errors``: slice the crop box first, then mask.

    The project builds a full-size crop mask per image and ANDs it with the depth-range mask over the
    whole map; slicing ``[top:bottom, left:right]`` first touches only the cropped ~54 % of the pixels
    (Garg crop) and allocates no mask of the full size. The selected pixels come out in the same
    row-major order, so the float64 errors are the same numbers.
    """
    import torch

    from undemon.eval.metrics import crop_box, error_vector
    from undemon.inference import disparity_to_depth_at_gt

    started = time.perf_counter()
    sums = torch.zeros(7, dtype=torch.float64)
    count = 0
    for i, gt in enumerate(gts):
        gt_t = torch.from_numpy(gt)
        depth = disparity_to_depth_at_gt(preds[i % len(preds)], tuple(gt_t.shape), focal[i], baseline[i])
        top, bottom, left, right = crop_box(*gt_t.shape, "garg")
        g = gt_t[top:bottom, left:right]
        mask = (g > 1e-3) & (g < 80.0)
        if not bool(mask.any()):
            continue
        p = depth[top:bottom, left:right][mask].double().clamp(1e-3, 80.0)
        sums += error_vector(g[mask].double(), p)
        count += 1
    names = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
    values = {k: float(v) for k, v in zip(names, (sums / count).unbind(), strict=True)}
    return time.perf_counter() - started, values


# ----------------------------------------------------------------------------------- KITTI scale
def write_kitti_scale_tree(root: Path, frames: int, points: int) -> tuple[Path, Path]:
    """A raw tree of ``frames`` frames with KITTI-sized scans (``points`` points, 360°) and a 375x1242
    calibration, written with the synthetic module's writers; returns ``(raw root, split file)``."""
    import numpy as np

    from undemon.data import synthetic as syn
    from undemon.kitti.calib import write_calib_file
    from undemon.kitti.files import write_velodyne
    from undemon.kitti.layout import RawLayout
    from undemon.kitti.splits import write_split_file

    rig = syn.make_rig(375, 1242)
    date = "2011_09_26"
    drive = f"{date}/{date}_drive_0001_sync"
    raw = RawLayout(root / "raw")
    write_calib_file(raw.cam_to_cam(date), syn.cam_to_cam_entries(rig))
    write_calib_file(raw.velo_to_cam(date), syn.velo_to_cam_entries(rig))
    rng = np.random.default_rng(0)
    # KITTI's HDL-64: 64 beams from +2° to -24.8°, ranges mostly 5-80 m; reflectance in [0, 1].
    for frame in range(frames):
        azimuth = rng.uniform(-np.pi, np.pi, points)
        elevation = np.deg2rad(rng.uniform(-24.8, 2.0, points))
        distance = rng.uniform(3.0, 80.0, points)
        xyz = np.stack(
            [
                distance * np.cos(elevation) * np.cos(azimuth),
                distance * np.cos(elevation) * np.sin(azimuth),
                distance * np.sin(elevation),
            ],
            axis=1,
        )
        scan = np.concatenate([xyz, rng.uniform(0, 1, (points, 1))], axis=1).astype(np.float32)
        write_velodyne(raw.velodyne(drive, frame), scan)
    split = raw.root / "splits" / "test_files.txt"
    write_split_file(split, [f"{drive} {i:010d} l" for i in range(frames)])
    return raw.root, split


# ------------------------------------------------------------------------------------------ case
def eval_case(
    preset: str = "bench_eigen",
    limit: int | None = None,
    kitti_frames: int = 12,
    threads: int | None = None,
    passes: int = 2,
) -> dict[str, Any]:
    """GT generation + evaluation of the preset's test split (a spawned child runs this)."""
    import numpy as np
    import torch

    from undemon.kitti.calib import load_raw_calib
    from undemon.kitti.lidar import load_gt_depths, save_gt_depths

    if threads:
        torch.set_num_threads(threads)
    started = time.perf_counter()
    root = bc.synthetic_root(preset)
    world_seconds = time.perf_counter() - started
    raw = root / "raw"
    sources = _sources(raw, raw / "splits" / "test_files.txt", limit)
    calibs = {s.calib_dir: load_raw_calib(s.calib_dir) for s in sources}
    focal = [float(calibs[s.calib_dir].projection(s.cam)[0, 0]) for s in sources]
    baseline = [float(calibs[s.calib_dir].baseline) for s in sources]
    preds = _predictions(*PRED_SIZE)

    # Warm the page cache and lazy imports on a few frames, so the timed pass measures the steady state.
    generate_gt(sources[:8])
    gt_runs, eval_runs = [], []
    for _ in range(passes):
        gt_seconds, gts = generate_gt(sources)
        eval_seconds, metrics = evaluate(gts, focal, baseline, preds)
        gt_runs.append(gt_seconds)
        eval_runs.append(eval_seconds)
    gt_best, eval_best = min(gt_runs), min(eval_runs)

    tracemalloc.start()
    generate_gt(sources[:1])
    _, gt_frame_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    # Per-image tensors are small (~50k pixels): intra-op threads may cost more than they save.
    threads_before = torch.get_num_threads()
    torch.set_num_threads(1)
    eval_seconds_1thread, _ = evaluate(gts, focal, baseline, preds)
    torch.set_num_threads(threads_before)

    fast_eval_seconds, fast_metrics = fast_evaluate(gts, focal, baseline, preds)
    metric_diff = max(abs(metrics[k] - fast_metrics[k]) for k in metrics)

    fast = FastDepthMaps()
    t0 = time.perf_counter()
    fast_maps = [fast(s.calib_dir, s.velo_path, s.cam) for s in sources]
    fast_seconds = time.perf_counter() - t0
    identical = all(np.array_equal(a, b) for a, b in zip(gts, fast_maps, strict=True))

    with tempfile.TemporaryDirectory(prefix="undemon-bench-gt-") as tmp:
        path = Path(tmp) / "gt_depths.npz"
        # export_gt_depths = the generation timed above + this save.
        t0 = time.perf_counter()
        save_gt_depths(path, gts)
        export_seconds = gt_best + time.perf_counter() - t0
        t0 = time.perf_counter()
        cached = load_gt_depths(path)
        load_seconds = time.perf_counter() - t0
        cache_bytes = path.stat().st_size
    assert len(cached) == len(gts)

    points = [int(s.velo_path.stat().st_size // 16) for s in sources[:20]]
    result: dict[str, Any] = {
        "preset": preset,
        "frames": len(sources),
        "gt_shape": list(gts[0].shape),
        "points_per_scan": float(np.mean(points)),
        "pred_size": list(PRED_SIZE),
        "world_seconds": world_seconds,
        "gt_seconds": gt_best,
        "eval_seconds": eval_best,
        "gt_seconds_runs": gt_runs,
        "eval_seconds_runs": eval_runs,
        "eval_seconds_1thread": eval_seconds_1thread,
        "eigen_eval_seconds": gt_best + eval_best,
        "metrics_of_stand_in_predictions": metrics,
        "gt_frame_tracemalloc_peak_mb": gt_frame_peak / 2**20,
        "gt_cache": {
            "export_seconds": export_seconds,
            "load_seconds": load_seconds,
            "bytes": cache_bytes,
            "cached_eigen_eval_seconds": load_seconds + eval_best,
        },
        "prototype": {
            "gt_seconds": fast_seconds,
            "speedup": gt_best / fast_seconds,
            "identical_maps": identical,
            "eval_seconds": fast_eval_seconds,
            "eval_speedup": eval_best / fast_eval_seconds,
            "eval_max_abs_metric_diff": metric_diff,
            "eigen_eval_seconds": fast_seconds + fast_eval_seconds,
        },
        "peak_rss_mb": round(bc.peak_rss_mb(), 1),
    }
    if kitti_frames:
        result["kitti_scale"] = _kitti_scale(kitti_frames, focal[0], baseline[0], fast)
    return result


def _kitti_scale(frames: int, focal: float, baseline: float, fast: FastDepthMaps) -> dict[str, Any]:
    """Per-frame GT + evaluation cost at real KITTI's scan and image size, scaled to 697 frames."""
    import numpy as np

    with tempfile.TemporaryDirectory(prefix="undemon-bench-kitti-") as tmp:
        raw, split = write_kitti_scale_tree(Path(tmp), frames, points=120_000)
        sources = _sources(raw, split)
        gt_seconds, gts = generate_gt(sources)
        eval_seconds, _ = evaluate(gts, [focal] * frames, [baseline] * frames, _predictions(*PRED_SIZE))
        t0 = time.perf_counter()
        fast_maps = [fast(s.calib_dir, s.velo_path, s.cam) for s in sources]
        fast_seconds = time.perf_counter() - t0
        identical = all(np.array_equal(a, b) for a, b in zip(gts, fast_maps, strict=True))
        fast_eval_seconds, _ = fast_evaluate(
            gts, [focal] * frames, [baseline] * frames, _predictions(*PRED_SIZE)
        )
    scale = 697 / frames
    return {
        "frames_measured": frames,
        "gt_shape": list(gts[0].shape),
        "points_per_scan": 120_000,
        "gt_seconds_697": gt_seconds * scale,
        "eval_seconds_697": eval_seconds * scale,
        "eigen_eval_seconds_697": (gt_seconds + eval_seconds) * scale,
        "prototype_gt_seconds_697": fast_seconds * scale,
        "prototype_eval_seconds_697": fast_eval_seconds * scale,
        "prototype_identical_maps": identical,
    }


def run(quick: bool = False, repeats: int | None = None) -> dict[str, Any]:
    """The topic's figures; ``repeats`` = timed passes over the split (default 2, best is reported)."""
    import torch

    if quick:
        case = bc.run_isolated("bench_eval:eval_case", inline=True, preset="tiny", kitti_frames=2, passes=1)
    else:
        case = bc.run_isolated(
            "bench_eval:eval_case", preset="bench_eigen", threads=torch.get_num_threads(), passes=repeats or 2
        )
    return {"case": case, "eigen_eval_seconds": case.get("eigen_eval_seconds")}


def print_tables(result: dict[str, Any]) -> None:
    c = result["case"]
    if "error" in c:
        print(f"eval: {c['error']}")
        return
    p = c["prototype"]
    rows = [
        [
            f"{c['preset']} ({c['frames']} frames, GT {c['gt_shape'][0]}x{c['gt_shape'][1]})",
            c["gt_seconds"],
            c["eval_seconds"],
            c["eigen_eval_seconds"],
            p["gt_seconds"],
            p["eval_seconds"],
            p["eigen_eval_seconds"],
            p["identical_maps"],
            c["peak_rss_mb"],
        ],
    ]
    k = c.get("kitti_scale")
    if k:
        rows.append(
            [
                f"KITTI size ({k['frames_measured']} frames x {697 / k['frames_measured']:.1f}, GT "
                f"{k['gt_shape'][0]}x{k['gt_shape'][1]})",
                k["gt_seconds_697"],
                k["eval_seconds_697"],
                k["eigen_eval_seconds_697"],
                k["prototype_gt_seconds_697"],
                k["prototype_eval_seconds_697"],
                k["prototype_gt_seconds_697"] + k["prototype_eval_seconds_697"],
                k["prototype_identical_maps"],
                "-",
            ]
        )
    header = ["data", "GT s", "eval s", "GT+eval s", "proto GT s", "proto eval s", "proto total s"]
    bc.print_table(
        "Eigen evaluation (GT from Velodyne + metrics; model pass excluded)",
        [*header, "identical", "peak RSS MB"],
        rows,
    )
    g = c["gt_cache"]
    print(
        f"GT cache: export {bc.fmt(g['export_seconds'])} s, load {bc.fmt(g['load_seconds'])} s "
        f"({g['bytes'] / 2**20:.1f} MiB); cached GT + eval = {bc.fmt(g['cached_eigen_eval_seconds'])} s; "
        f"eval with 1 thread {bc.fmt(c.get('eval_seconds_1thread'))} s; prototype metric deviation "
        f"{bc.fmt(p['eval_max_abs_metric_diff'])}; one frame's GT tracemalloc peak "
        f"{bc.fmt(c['gt_frame_tracemalloc_peak_mb'])} MiB\n"
    )


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    args = parser.parse_args()
    result = run(quick=args.quick, repeats=args.repeats)
    result["command"] = bc.command_line()
    print_tables(result)
    if args.json:
        bc.write_json_atomic(args.json, result)


if __name__ == "__main__":
    main()
