"""KITTI at its real size: image decode + resize per loader worker, the workers a GPU step needs, the
KITTI-shaped world's generation time per frame, and eval.py over all 697 Eigen test lines.

What is measured (``kitti`` section of ``benchmarks/results.json``):

* ``decode``: one 375x1242 frame of the KITTI-shaped world saved as PNG (zlib level 1, as the world
  writes it, and level 6, PIL's default and closer to KITTI's own files) and as JPEG (quality 92, the
  usual conversion), decoded and BOX-resized to 256x512 float32 (``undemon.kitti.files``): median ms per
  image with PIL, with the ``fastdecode`` decoders (libjpeg-turbo via simplejpeg, libspng via pyspng),
  and with PIL's JPEG draft mode where it applies (a target at most half the native size in both
  dimensions: not 256x512, so the ``draft_128x384`` row). ``max_abs_diff`` against PIL's full decode.
* ``dataset``: ``KittiRawDataset.__getitem__`` (everything a loader worker does per sample: decode and
  resize of every view, intrinsics, collate-ready tensors) on KITTI-shaped trees in PNG and JPEG, at
  256x512 for ``num_frames`` 1, 2 and 3, in one process = one worker: ``samples_per_s_per_worker``.
* ``workers_needed``: ``ceil(step_rate · batch / samples_per_s_per_worker)`` for a ``d_dis_p`` step at
  256x512, batch 4, at ``--gpu-its`` iterations/s (default 20, a current-GPU rate).
* ``world``: :func:`undemon.synth.writer.generate_kitti` time per stereo frame (both views at the
  date's native size, PNG or JPEG, Velodyne scan) at ``render_scale`` 1 and 0.2, and the estimate for
  the 697 Eigen frames.
* ``eigen_697`` (not with ``--quick``): a KITTI-shaped world holding the whole Eigen test list (697
  lines, no neighbours), then ``python eval.py data=kitti_eigen`` over it with an untrained 64x192
  checkpoint: the evaluated image count and the seconds.

    python benchmarks/bench_kitti.py [--quick] [--json out.json] [--gpu-its 20] [--skip-697]
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

NATIVE = (375, 1242)
TARGET = (256, 512)
#: A network size at most half of 375x1242 in both dimensions, where JPEG draft mode applies.
SMALL = (128, 384)
BATCH = 4
GPU_ITS = 20.0


def _world(
    root: Path, splits: tuple[str, ...], image_ext: str, workers: int = 1, **kwargs: Any
) -> dict[str, Any]:
    from undemon.synth.planner import KittiWorldSpec
    from undemon.synth.writer import generate_kitti

    return generate_kitti(root, KittiWorldSpec(splits=splits, image_ext=image_ext, **kwargs), workers=workers)


def decode_case(repeats: int, tmp: str) -> dict[str, Any]:
    """Median ms per 375x1242 image: decode + BOX resize to 256x512 + float tensor, per decoder."""
    import numpy as np
    from PIL import Image

    from undemon.kitti import files

    tmp_dir = Path(tmp)
    _world(
        tmp_dir / "decode_world",
        ("pkg://eigen/test_files.txt",),
        "png",
        drives=1,
        frames_per_drive=1,
        neighbours=False,
    )
    source = next((tmp_dir / "decode_world/raw").rglob("image_02/data/*.png"))
    pixels = np.asarray(Image.open(source).convert("RGB"))
    paths = {"png_level1": source, "png_level6": tmp_dir / "l6.png", "jpg_q92": tmp_dir / "q92.jpg"}
    Image.fromarray(pixels).save(paths["png_level6"], compress_level=6)
    Image.fromarray(pixels).save(paths["jpg_q92"], quality=92)
    rows: dict[str, Any] = {"fast_decoders": sorted(files._FAST)}
    for name, path in paths.items():
        reference = files.image_to_tensor(files.read_image(path), TARGET)
        cases = {
            "pil": lambda p=path: files.rgb_to_tensor(files.decode_rgb(p, fast=False), TARGET),
            "fast": lambda p=path: files.rgb_to_tensor(files.decode_rgb(p), TARGET),
            "pil_decode_only": lambda p=path: files.decode_rgb(p, fast=False),
            "fast_decode_only": lambda p=path: files.decode_rgb(p),
        }
        entry: dict[str, Any] = {"bytes": path.stat().st_size}
        for case, fn in cases.items():
            timing = bc.time_calls(fn, repeats=repeats, warmup=2)
            entry[case] = {"median_ms": round(timing.median * 1e3, 3), "best_ms": round(timing.best * 1e3, 3)}
            if not case.endswith("decode_only"):
                entry[case]["max_abs_diff"] = float((fn() - reference).abs().max())
        if name.startswith("jpg"):
            # Draft mode: libjpeg's DCT-domain 1/2, 1/4, 1/8 scaling, only for targets <= half the size.
            def draft(p: Path = path) -> Any:
                with Image.open(p) as img:
                    img.draft("RGB", (SMALL[1], SMALL[0]))
                    img.load()
                    return files.rgb_to_tensor(np.asarray(img.convert("RGB")), SMALL)

            full = files.image_to_tensor(files.read_image(path), SMALL)
            timing = bc.time_calls(draft, repeats=repeats, warmup=2)
            plain = bc.time_calls(lambda p=path: files.image_to_tensor(files.read_image(p), SMALL), repeats)
            entry["draft_128x384"] = {
                "median_ms": round(timing.median * 1e3, 3),
                "full_decode_median_ms": round(plain.median * 1e3, 3),
                "max_abs_diff": float((draft() - full).abs().max()),
                "mean_abs_diff": float((draft() - full).abs().mean()),
            }
        rows[name] = entry
    return rows


def dataset_case(repeats: int, tmp: str, fast: bool) -> dict[str, Any]:
    """Samples/s of ``KittiRawDataset.__getitem__`` at 256x512 on PNG and JPEG trees (one process)."""
    import torch

    from undemon.data.datasets import KittiRawDataset
    from undemon.kitti import files

    torch.set_num_threads(1)  # a loader worker runs single-threaded
    if not fast:
        files._FAST.clear()
    out: dict[str, Any] = {"fast_decoders": sorted(files._FAST)}
    for ext in ("png", "jpg"):
        root = Path(tmp) / f"dataset_{ext}"
        _world(
            root,
            ("pkg://eigen_full/train_files.txt",),
            ext,
            drives=1,
            frames_per_drive=6,
            render_scale=0.2,
        )
        split = root / "raw/splits/eigen_full/train_files.txt"
        for num_frames in (1, 2, 3):
            dataset = KittiRawDataset(root / "raw", split, *TARGET, num_frames=num_frames, image_ext=ext)
            n = len(dataset)
            state = {"i": 0}

            def one(d: KittiRawDataset = dataset, s: dict = state, n: int = n) -> None:
                d[s["i"] % n]
                s["i"] += 1

            timing = bc.time_calls(one, repeats=max(repeats, n), warmup=1)
            out[f"{ext}_n{num_frames}"] = {
                "median_ms_per_sample": round(timing.median * 1e3, 2),
                "samples_per_s_per_worker": round(1.0 / timing.median, 2),
                "images_per_sample": 2 * num_frames,
            }
    return out


def world_case(tmp: str, frames: int) -> dict[str, Any]:
    """Generation seconds per stereo frame at native size, rendered at scale 1 and 0.2, PNG and JPEG."""
    out: dict[str, Any] = {}
    for scale in (1.0, 0.2):
        for ext in ("png", "jpg"):
            manifest = _world(
                Path(tmp) / f"world_{scale}_{ext}",
                ("pkg://eigen/test_files.txt",),
                ext,
                drives=1,
                frames_per_drive=frames,
                neighbours=False,
                render_scale=scale,
            )
            out[f"scale{scale}_{ext}"] = {
                "frames": manifest["counts"]["stereo_frames_rendered"],
                "seconds_per_frame": manifest["seconds_per_frame"],
                "cpu_seconds_per_frame": manifest["cpu_seconds_per_frame"],
                "eigen_697_cpu_minutes": round(697 * manifest["cpu_seconds_per_frame"] / 60, 1),
            }
    return out


def eigen_697_case(tmp: str, workers: int, render_scale: float) -> dict[str, Any]:
    """The whole Eigen test list in a KITTI-shaped world, then eval.py over all 697 lines."""
    import torch

    from undemon.model import UnDEMoN

    root = Path(tmp) / "eigen697"
    started = time.perf_counter()
    manifest = _world(
        root,
        ("pkg://eigen/test_files.txt",),
        "jpg",
        neighbours=False,
        render_scale=render_scale,
        workers=workers,
    )
    generation = time.perf_counter() - started
    torch.manual_seed(0)
    model = UnDEMoN(model=bc.data_config("default", 64, 192, 1, "d")[1], height=64, width=192, num_frames=1)
    ckpt = Path(tmp) / "d_64x192.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, ckpt)
    out_dir = Path(tmp) / "eval697"
    command = [
        sys.executable,
        str(bc.REPO_ROOT / "eval.py"),
        f"ckpt_path={ckpt}",
        "data=kitti_eigen",
        f"data.root={root / 'raw'}",
        "data.dataset.image_ext=jpg",
        f"paths.data_dir={Path(tmp) / 'data'}",
        f"hydra.run.dir={out_dir}",
        f"num_workers={workers}",
    ]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=3600, cwd=bc.REPO_ROOT)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        return {"error": done.stderr[-2000:]}
    report = json.loads((out_dir / "eval_metrics.json").read_text())
    return {
        "lines": manifest["splits"]["eigen/test_files.txt"]["lines"],
        "generation_seconds": round(generation, 1),
        "generation_cpu_seconds_per_frame": manifest["cpu_seconds_per_frame"],
        "render_scale": render_scale,
        "workers": workers,
        "eval_seconds": round(seconds, 1),
        "evaluated_images": report["counts"]["num_images"],
        "abs_rel_untrained": report["metrics"]["abs_rel"],
        "command": "python eval.py ckpt_path=<untrained d, 64x192> data=kitti_eigen data.root=<world>/raw"
        " data.dataset.image_ext=jpg",
    }


def workers_needed(dataset: dict[str, Any], gpu_its: float, batch: int = BATCH) -> dict[str, Any]:
    """Workers for ``gpu_its`` steps/s of ``batch`` samples, from the per-worker sample rates."""
    needed = gpu_its * batch
    out: dict[str, Any] = {"samples_per_s_needed": needed, "gpu_its": gpu_its, "batch": batch}
    for key, value in dataset.items():
        if isinstance(value, dict) and "samples_per_s_per_worker" in value:
            out[key] = math.ceil(needed / value["samples_per_s_per_worker"])
    return out


def run(
    quick: bool = False, repeats: int | None = None, gpu_its: float = GPU_ITS, skip_697: bool = False
) -> dict[str, Any]:
    repeats = repeats or (3 if quick else 20)
    with tempfile.TemporaryDirectory(prefix="bench_kitti_") as tmp:
        section: dict[str, Any] = {"native": list(NATIVE), "target": list(TARGET)}
        section["decode"] = bc.run_isolated("bench_kitti:decode_case", inline=quick, repeats=repeats, tmp=tmp)
        for fast in (False, True):
            key = "dataset_fast" if fast else "dataset_pil"
            section[key] = bc.run_isolated(
                "bench_kitti:dataset_case", inline=quick, repeats=repeats, tmp=tmp, fast=fast
            )
            section[f"workers_needed_{'fast' if fast else 'pil'}"] = workers_needed(section[key], gpu_its)
        section["world"] = bc.run_isolated(
            "bench_kitti:world_case", inline=quick, tmp=tmp, frames=1 if quick else 3
        )
        if not (quick or skip_697):
            section["eigen_697"] = bc.run_isolated(
                "bench_kitti:eigen_697_case", tmp=tmp, workers=2, render_scale=0.2, timeout=7200
            )
    return section


def tables(section: dict[str, Any]) -> list[bc.Table]:
    out = []
    decode = section["decode"]
    if "error" in decode:
        print(f"kitti decode: {decode['error']}")
    else:
        rows = []
        for name in ("png_level1", "png_level6", "jpg_q92"):
            d = decode[name]
            rows.append(
                [
                    name,
                    d["bytes"] // 1024,
                    d["pil"]["median_ms"],
                    d["fast"]["median_ms"],
                    d["pil_decode_only"]["median_ms"],
                    d["fast_decode_only"]["median_ms"],
                    d["fast"]["max_abs_diff"],
                ]
            )
        out.append(
            bc.Table(
                f"decode + BOX resize {NATIVE[0]}x{NATIVE[1]} -> {TARGET[0]}x{TARGET[1]} (ms per image, "
                f"median; fast = {', '.join(decode['fast_decoders']) or 'not installed'})",
                ["file", "KB", "PIL", "fast", "PIL decode", "fast decode", "max diff"],
                rows,
            )
        )
        draft = decode["jpg_q92"].get("draft_128x384")
        if draft:
            out.append(
                bc.Table(
                    f"JPEG draft mode to {SMALL[0]}x{SMALL[1]} (ms per image, median)",
                    ["draft", "full decode", "max abs diff", "mean abs diff"],
                    [
                        [
                            draft["median_ms"],
                            draft["full_decode_median_ms"],
                            draft["max_abs_diff"],
                            draft["mean_abs_diff"],
                        ]
                    ],
                )
            )
    for key in ("dataset_pil", "dataset_fast"):
        d = section.get(key, {})
        if "error" in d:
            print(f"{key}: {d['error']}")
            continue
        w = section[f"workers_needed_{key.split('_')[1]}"]
        rows = [
            [k, v["images_per_sample"], v["median_ms_per_sample"], v["samples_per_s_per_worker"], w[k]]
            for k, v in d.items()
            if isinstance(v, dict)
        ]
        out.append(
            bc.Table(
                f"KittiRawDataset at {TARGET[0]}x{TARGET[1]}, one worker ({key}); workers for d_dis_p at "
                f"{w['gpu_its']:g} it/s x batch {w['batch']} = {w['samples_per_s_needed']:g} samples/s",
                ["tree_num_frames", "images", "ms/sample", "samples/s/worker", "workers needed"],
                rows,
            )
        )
    world = section.get("world", {})
    if "error" in world:
        print(f"kitti world: {world['error']}")
    else:
        out.append(
            bc.Table(
                "KITTI-shaped world generation (stereo frame at native size + Velodyne scan)",
                ["case", "frames", "s/frame", "CPU-s/frame", "697 frames, CPU-min"],
                [
                    [
                        k,
                        v["frames"],
                        v["seconds_per_frame"],
                        v["cpu_seconds_per_frame"],
                        v["eigen_697_cpu_minutes"],
                    ]
                    for k, v in world.items()
                    if isinstance(v, dict)
                ],
            )
        )
    e = section.get("eigen_697")
    if e and "error" in e:
        print(f"eigen_697: {e['error']}")
    elif e:
        out.append(
            bc.Table(
                f"eval.py over all {e['lines']} Eigen test lines (KITTI-shaped world, JPEG, render scale "
                f"{e['render_scale']:g}, {e['workers']} workers; untrained checkpoint)",
                ["generation s", "CPU-s/frame", "eval s", "evaluated images", "abs rel (untrained)"],
                [
                    [
                        e["generation_seconds"],
                        e["generation_cpu_seconds_per_frame"],
                        e["eval_seconds"],
                        e["evaluated_images"],
                        e["abs_rel_untrained"],
                    ]
                ],
            )
        )
    return out


def main() -> None:
    parser = bc.base_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--gpu-its", type=float, default=GPU_ITS, help="GPU steps/s to feed (default 20)")
    parser.add_argument("--skip-697", action="store_true", help="leave out the 697-line world and eval")
    args = parser.parse_args()
    usage = bc.Usage()
    section = run(quick=args.quick, repeats=args.repeats, gpu_its=args.gpu_its, skip_697=args.skip_697)
    section["machine"] = bc.machine_info()
    bc.finish(sys.modules[__name__], section, usage, args.json)


if __name__ == "__main__":
    main()
