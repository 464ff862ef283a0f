"""Ground truth and Eigen-split evaluation: the LiDAR ground truth against the plain recipe, the GT cache,
and GT + metrics for 697 frames.

What is measured (``eval`` section of ``benchmarks/results.json``):

* ``gt_reference``, at KITTI's size (scans of 120k points over 360°, 375x1242 calibration,
  :func:`bench_common.write_kitti_size_tree`): :func:`undemon.kitti.lidar.generate_depth_map` against
  ``reference_depth_map`` of ``tests/reference.py`` (the recipe written plainly: homogeneous projection,
  ``round - 1``, in-image filter, ``np.minimum.at`` over ``(row, col)``), side by side in one process,
  interleaved pass by pass; ``speedup`` = best reference pass ÷ best fast pass over the same frames, for
  ``lidar_x`` ground truth; the maps are compared for equality in both GT modes.
* ``cache_reference``: building the GT cache of those frames — :func:`~undemon.kitti.lidar.export_gt_depths`
  against the plain recipe followed by monodepth2's archive (a compressed object array of dense maps);
  the cache's load time and size.
* ``case``, on the ``bench_eigen`` world (697 test frames in the raw layout): ``gt_seconds`` =
  ground truth of every frame (what the test loader does per sample with ``gt_source=lidar_x``),
  ``eval_seconds`` = :func:`~undemon.inference.disparity_to_depth_at_gt` +
  :class:`~undemon.eval.metrics.DepthMetrics` for every frame given 256x512 disparities (the model pass
  is excluded), best of the passes; ``eigen_eval_seconds`` is their sum. ``kitti_scale``: the same per
  frame on the KITTI-size frames, scaled to 697.

Peak memory: the child's peak RSS, and the ``tracemalloc`` peak of one frame's GT generation.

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
EIGEN_FRAMES = 697


def _sources(raw_root: Path, split: Path, limit: int | None = None) -> list[Any]:
    from undemon.kitti.lidar import GtLocation
    from undemon.kitti.splits import parse_split_file

    entries = parse_split_file(split)[:limit]
    return [GtLocation.from_entry(raw_root, e) for e in entries]


def _predictions(height: int, width: int) -> list[Any]:
    """Smooth positive disparities (fraction of width) standing in for the model's outputs."""
    import torch
    import torch.nn.functional as F

    torch.manual_seed(0)
    coarse = 0.01 + 0.05 * torch.rand(DISTINCT_PREDICTIONS, 1, height // 16, width // 16)
    return list(F.interpolate(coarse, size=(height, width), mode="bilinear", align_corners=False)[:, 0])


def generate_gt(sources: list[Any], fn: Any = None, gt_source: str = "lidar_x") -> tuple[float, list[Any]]:
    """Seconds and maps of ``fn`` (default :func:`generate_depth_map`) over ``sources``."""
    from undemon.kitti.lidar import generate_depth_map

    fn = fn or generate_depth_map
    vel_depth = gt_source == "lidar_x"
    started = time.perf_counter()
    maps = [fn(s.calib_dir, s.velo_path, s.cam, vel_depth=vel_depth) for s in sources]
    return time.perf_counter() - started, maps


def evaluate(
    gts: list[Any], focal: list[float], baseline: list[float], preds: list[Any]
) -> tuple[float, dict[str, float]]:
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


def save_monodepth2_archive(path: Path, depths: list[Any]) -> None:
    """monodepth2's ``export_gt_depths.py`` output: ``np.savez_compressed(data=<object array of maps>)``
    (the reference cache build)."""
    import numpy as np

    ragged = np.empty(len(depths), dtype=object)
    for i, depth in enumerate(depths):
        ragged[i] = depth
    np.savez_compressed(path, data=ragged)


# ----------------------------------------------------------------------------------- KITTI scale
def reference_case(frames: int = 24, passes: int = 5, points: int = bc.KITTI_POINTS) -> dict[str, Any]:
    """The fast GT and cache build against the plain recipe at KITTI's size (a spawned child runs this)."""
    import numpy as np

    from undemon.kitti.lidar import export_gt_depths, load_gt_depths

    sys.path.insert(0, str(bc.REPO_ROOT / "tests"))  # the plain recipe is a test oracle
    from reference import reference_depth_map

    with tempfile.TemporaryDirectory(prefix="undemon-bench-kitti-") as tmp:
        raw, split = bc.write_kitti_size_tree(Path(tmp), frames, points)
        sources = _sources(raw, split)
        generate_gt(sources[:2])  # page cache and lazy imports
        generate_gt(sources[:2], reference_depth_map)
        ref_runs, fast_runs = [], []
        for _ in range(passes):
            ref_seconds, ref_maps = generate_gt(sources, reference_depth_map)
            fast_seconds, fast_maps = generate_gt(sources)
            ref_runs.append(ref_seconds)
            fast_runs.append(fast_seconds)
        identical = {
            "lidar_x": all(np.array_equal(a, b) for a, b in zip(ref_maps, fast_maps, strict=True)),
            "camera_z": all(
                np.array_equal(a, b)
                for a, b in zip(
                    generate_gt(sources, reference_depth_map, "camera_z")[1],
                    generate_gt(sources, None, "camera_z")[1],
                    strict=True,
                )
            ),
        }
        tracemalloc.start()
        generate_gt(sources[:1])
        _, frame_peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()

        cache_ref, cache_fast, load_runs = [], [], []
        for i in range(max(2, passes // 2)):
            path_ref, path_fast = Path(tmp) / f"md2_{i}.npz", Path(tmp) / f"ours_{i}.npz"
            t0 = time.perf_counter()
            save_monodepth2_archive(path_ref, generate_gt(sources, reference_depth_map)[1])
            t1 = time.perf_counter()
            export_gt_depths(sources, path_fast)
            t2 = time.perf_counter()
            loaded = load_gt_depths(path_fast)
            t3 = time.perf_counter()
            cache_ref.append(t1 - t0)
            cache_fast.append(t2 - t1)
            load_runs.append(t3 - t2)
        cache_identical = all(np.array_equal(a, b) for a, b in zip(loaded, fast_maps, strict=True))
        sizes = {"reference_bytes": path_ref.stat().st_size, "bytes": path_fast.stat().st_size}
        shape = list(fast_maps[0].shape)
        filled = float(np.mean([np.count_nonzero(m) / m.size for m in fast_maps]))
    return {
        "frames": frames,
        "points_per_scan": points,
        "gt_shape": shape,
        "filled_fraction": filled,
        "gt_reference": {
            "reference_seconds_runs": ref_runs,
            "fast_seconds_runs": fast_runs,
            "reference_ms_per_frame": min(ref_runs) / frames * 1e3,
            "fast_ms_per_frame": min(fast_runs) / frames * 1e3,
            "speedup": min(ref_runs) / min(fast_runs),
            "identical_maps": identical,
            "frame_tracemalloc_peak_mb": frame_peak / 2**20,
        },
        "cache_reference": {
            "reference_seconds_runs": cache_ref,
            "seconds_runs": cache_fast,
            "speedup": min(cache_ref) / min(cache_fast),
            "load_seconds": min(load_runs),
            "identical_after_load": cache_identical,
            **sizes,
        },
    }


# ------------------------------------------------------------------------------------------ case
def eval_case(
    preset: str = "bench_eigen", limit: int | None = None, passes: int = 2, threads: int | None = None
) -> dict[str, Any]:
    """GT generation + evaluation of the preset's test split (a spawned child runs this)."""
    import torch

    from undemon.kitti.calib import load_raw_calib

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

    generate_gt(sources[:8])  # page cache and lazy imports: the timed passes measure the steady state
    gt_runs, eval_runs = [], []
    for _ in range(passes):
        gt_seconds, gts = generate_gt(sources)
        eval_seconds, metrics = evaluate(gts, focal, baseline, preds)
        gt_runs.append(gt_seconds)
        eval_runs.append(eval_seconds)
    points = [int(s.velo_path.stat().st_size // 16) for s in sources[:20]]
    return {
        "preset": preset,
        "frames": len(sources),
        "gt_shape": list(gts[0].shape),
        "points_per_scan": sum(points) / len(points),
        "pred_size": list(PRED_SIZE),
        "world_seconds": world_seconds,
        "gt_seconds": min(gt_runs),
        "eval_seconds": min(eval_runs),
        "gt_seconds_runs": gt_runs,
        "eval_seconds_runs": eval_runs,
        "eigen_eval_seconds": min(gt_runs) + min(eval_runs),
        "metrics_of_stand_in_predictions": metrics,
        "peak_rss_mb": round(bc.peak_rss_mb(), 1),
    }


def kitti_scale_case(frames: int = 12, passes: int = 2) -> dict[str, Any]:
    """Per-frame GT + evaluation cost at real KITTI's scan and image size, scaled to 697 frames."""
    from undemon.synth.rig import make_rig

    rig = make_rig(375, 1242)
    focal, baseline = float(rig.P_rect(2)[0, 0]), float(rig.baseline)
    with tempfile.TemporaryDirectory(prefix="undemon-bench-kitti-") as tmp:
        raw, split = bc.write_kitti_size_tree(Path(tmp), frames)
        sources = _sources(raw, split)
        generate_gt(sources[:2])
        runs = []
        for _ in range(passes):
            gt_seconds, gts = generate_gt(sources)
            eval_seconds, _ = evaluate(gts, [focal] * frames, [baseline] * frames, _predictions(*PRED_SIZE))
            runs.append((gt_seconds, eval_seconds))
    scale = EIGEN_FRAMES / frames
    gt_best, eval_best = min(r[0] for r in runs), min(r[1] for r in runs)
    return {
        "frames_measured": frames,
        "gt_shape": list(gts[0].shape),
        "points_per_scan": bc.KITTI_POINTS,
        "gt_seconds_697": gt_best * scale,
        "eval_seconds_697": eval_best * scale,
        "eigen_eval_seconds_697": (gt_best + eval_best) * scale,
    }


def run(quick: bool = False, repeats: int | None = None) -> dict[str, Any]:
    """The topic's figures; ``repeats`` = timed passes (default 5 for the reference comparison, 2 over
    the split; the best pass is reported)."""
    import torch

    threads = torch.get_num_threads()
    if quick:
        reference = bc.run_isolated("bench_eval:reference_case", inline=True, frames=2, passes=1)
        case = bc.run_isolated("bench_eval:eval_case", inline=True, preset="tiny", passes=1)
        kitti = bc.run_isolated("bench_eval:kitti_scale_case", inline=True, frames=2, passes=1)
    else:
        reference = bc.run_isolated("bench_eval:reference_case", passes=repeats or 5)
        case = bc.run_isolated(
            "bench_eval:eval_case", preset="bench_eigen", threads=threads, passes=repeats or 2
        )
        kitti = bc.run_isolated("bench_eval:kitti_scale_case", passes=repeats or 2)
    return {
        "reference": reference,
        "case": case,
        "kitti_scale": kitti,
        "gt_speedup_vs_reference": reference.get("gt_reference", {}).get("speedup"),
        "gt_cache_speedup_vs_reference": reference.get("cache_reference", {}).get("speedup"),
        "eigen_eval_seconds": case.get("eigen_eval_seconds"),
    }


def tables(result: dict[str, Any]) -> list[bc.Table]:
    out = []
    ref = result["reference"]
    if "error" in ref:
        print(f"eval reference: {ref['error']}")
    else:
        g, c = ref["gt_reference"], ref["cache_reference"]
        height, width = ref["gt_shape"]
        size = f"{ref['frames']} frames, {ref['points_per_scan']} points, {height}x{width}"
        out.append(
            bc.Table(
                f"LiDAR ground truth at KITTI size against the plain recipe ({size}; best of "
                f"{len(g['fast_seconds_runs'])} interleaved passes)",
                ["what", "reference", "ours", "speed-up", "identical"],
                [
                    [
                        "generate_depth_map, ms/frame",
                        g["reference_ms_per_frame"],
                        g["fast_ms_per_frame"],
                        g["speedup"],
                        "lidar_x: {lidar_x}, camera_z: {camera_z}".format(**g["identical_maps"]),
                    ],
                    [
                        "cache build (GT + archive), s",
                        min(c["reference_seconds_runs"]),
                        min(c["seconds_runs"]),
                        c["speedup"],
                        c["identical_after_load"],
                    ],
                    ["archive MiB", c["reference_bytes"] / 2**20, c["bytes"] / 2**20, "-", "-"],
                ],
            )
        )
    case, kitti = result["case"], result["kitti_scale"]
    rows = []
    if "error" not in case:
        rows.append(
            [
                f"{case['preset']} ({case['frames']} frames, GT {case['gt_shape'][0]}x{case['gt_shape'][1]}, "
                f"{case['points_per_scan']:.0f} points)",
                case["gt_seconds"],
                case["eval_seconds"],
                case["eigen_eval_seconds"],
                case["peak_rss_mb"],
            ]
        )
    if "error" not in kitti:
        rows.append(
            [
                f"KITTI size ({kitti['frames_measured']} frames scaled to {EIGEN_FRAMES})",
                kitti["gt_seconds_697"],
                kitti["eval_seconds_697"],
                kitti["eigen_eval_seconds_697"],
                kitti["peak_rss_mb"],
            ]
        )
    for name, part in (("case", case), ("kitti_scale", kitti)):
        if "error" in part:
            print(f"eval {name}: {part['error']}")
    out.append(
        bc.Table(
            "Eigen evaluation (GT from Velodyne + metrics; model pass excluded)",
            ["data", "GT s", "eval s", "GT + eval s", "peak RSS MB"],
            rows,
        )
    )
    return out


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    args = parser.parse_args()
    usage = bc.Usage()
    result = run(quick=args.quick, repeats=args.repeats)
    bc.finish(sys.modules[__name__], result, usage, args.json)


if __name__ == "__main__":
    main()
