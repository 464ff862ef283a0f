"""One-GPU table and the paper recipe's projected wall time, in under 5 minutes. Run through ``gpu.sh``.

Rows (``ROWS``), each :func:`bench_train.train_case` — the real Lightning loop with augmentation, all
losses, backward, Adam and logging, one decoded batch fed from host memory and transferred every step as
a loader's batches are — on ``cuda:0`` at 256x512, batch 4 and 8:

* ``fp32``: ``trainer.precision=32-true``, eager;
* ``bf16-mixed``: eager;
* ``trainer=gpu``: exactly what ``conf/trainer/gpu.yaml`` composes to (read from the composed config,
  not repeated here): bf16-mixed, channels_last, compiled nets and losses, cuDNN benchmark.

Each row has steps/s, samples/s, full/bare and the peak GPU memory (``torch.cuda.max_memory_allocated``).
``loader``: the real training DataLoader (``trainer=gpu``'s data settings: pinned memory, persistent
workers; as many workers as the machine has cores, minus one for the main process) over a KITTI-size
raw tree (375x1242 PNGs, :func:`bench_common.write_kitti_size_tree`), resizing to 256x512, batch 4, no
decoded-image cache (KITTI's 45K training frames do not fit one).

``projection``: the paper recipe (``experiment=paper_kitti``: 240K iterations at batch 4, validation of
the 1776 ``eigen_full`` val frames every 5000 steps) on this machine: per step the slower of the
``trainer=gpu`` batch-4 step and the loader's batch time (the workers run beside the GPU), plus the
validation passes at the measured DispNet inference rate. Target: ≤ 2.5 h on one H100-class GPU.

Rows run cheapest first in one process; a row is skipped with a message once ``--budget`` seconds would
be exceeded, so the script always finishes in time. Without CUDA (or with ``--dry-run``) every code path
runs on the CPU at 64x128, batch 2, one step per row, compilation off: a check of the script, not a
measurement.

    python benchmarks/bench_gpu.py [--budget 270] [--dry-run] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc
import bench_train

#: (batch, row name) in running order: eager rows first (cheap), compiled rows last.
ROWS: tuple[tuple[int, str], ...] = (
    (4, "fp32"),
    (8, "fp32"),
    (4, "bf16-mixed"),
    (8, "bf16-mixed"),
    (4, "trainer=gpu"),
    (8, "trainer=gpu"),
)
#: Compilation of the nets and losses before the first compiled step, seconds (a conservative guess
#: until measured on a GPU); a compiled row is started only while the budget still covers it.
COMPILE_ALLOWANCE_S = 90.0
PAPER_STEPS, PAPER_BATCH, PAPER_VAL_EVERY, PAPER_VAL_FRAMES = 240_000, 4, 5000, 1776
TARGET_HOURS = 2.5


def gpu_settings() -> dict[str, Any]:
    """``train_case`` switches that ``trainer=gpu`` composes to, and its data settings."""
    cfg = bc.compose_config(["trainer=gpu"])
    speed = cfg.model.speed
    return {
        "train_case": {
            "precision": str(cfg.trainer.precision),
            "channels_last": bool(speed.channels_last),
            "compile_nets": bool(speed.compile_nets),
            "compile_losses": bool(speed.compile_losses),
            "benchmark": cfg.trainer.benchmark,
        },
        "pin_memory": bool(cfg.data.pin_memory),
    }


def row_kwargs(name: str, settings: dict[str, Any]) -> dict[str, Any]:
    if name == "trainer=gpu":
        return dict(settings["train_case"])
    return {"precision": "32-true" if name == "fp32" else name, "benchmark": True}


def inference_rate(height: int, width: int, batch: int, device: Any, repeats: int) -> dict[str, Any]:
    """DispNet validation throughput through :func:`undemon.inference.prepare_dispnet` (auto backend,
    float32, as validation runs), images/s."""
    import torch

    from undemon.inference import prepare_dispnet
    from undemon.nets import DispNet

    net = prepare_dispnet(DispNet(), device, "auto", "32-true", size=(height, width))
    x = torch.rand(batch, 3, height, width, device=device)

    def run() -> None:
        net(x)
        if device.type == "cuda":
            torch.cuda.synchronize()

    timing = bc.time_calls(run, repeats=repeats, warmup=2)
    return {"backend": net.backend, "batch": batch, "images_per_s": batch / timing.median}


def loader_rate(
    height: int, width: int, batch: int, workers: int, frames: int, batches: int
) -> dict[str, Any]:
    """Samples/s of the real training DataLoader over a KITTI-size tree (first batch excluded)."""
    import torch

    from undemon.data.datamodule import StereoDataModule
    from undemon.kitti.splits import write_split_file

    with tempfile.TemporaryDirectory(prefix="undemon-bench-kitti-") as tmp:
        started = time.perf_counter()
        raw, split = bc.write_kitti_size_tree(Path(tmp), frames, points=None, images=True, temporal=True)
        lines = split.read_text().splitlines()
        # The same frames listed repeatedly: enough samples for every worker, each still decoded anew.
        repeated = raw / "splits" / "train_files.txt"
        write_split_file(repeated, lines * max(1, (batches + 2) * batch // len(lines) + 1), durable=False)
        written = time.perf_counter() - started
        data_cfg, _, _ = bc.data_config(
            None,
            height,
            width,
            batch,
            root=raw,
            extra=[
                f"data.train_split={repeated}",
                f"data.val_split={repeated}",
                f"data.test_split={repeated}",
                f"data.num_workers={workers}",
                "data.dataset.cache_mb=0",
                "++data.dataset.image_ext=png",
            ],
        )
        dm = StereoDataModule(data_cfg)
        dm.setup("fit")
        loader = dm.train_dataloader()
        iterator = iter(loader)
        next(iterator)  # worker start-up
        samples, t0 = 0, time.perf_counter()
        for i, item in enumerate(iterator):
            if torch.cuda.is_available():
                item["left"].to("cuda", non_blocking=True)
            samples += item["left"].shape[0]
            if i + 1 >= batches:
                break
        seconds = time.perf_counter() - t0
        del iterator, loader
    return {
        "workers": workers,
        "batch": batch,
        "size": [height, width],
        "native_size": list(bc.KITTI_SIZE),
        "pin_memory": data_cfg.pin_memory,
        "samples_per_s": samples / seconds,
        "tree_seconds": written,
    }


def projection(rows: dict[str, Any], loader: dict[str, Any], inference: dict[str, Any]) -> dict[str, Any]:
    """Projected wall time of the paper recipe from the measured rates (see the module docstring)."""
    default = rows.get(f"b{PAPER_BATCH} trainer=gpu", {})
    measured = {k: r for k, r in rows.items() if k.startswith(f"b{PAPER_BATCH} ") and "steps_per_s" in r}
    if not measured or "samples_per_s" not in loader:
        return {"error": "no batch-4 row or loader rate measured"}
    row_name = (
        f"b{PAPER_BATCH} trainer=gpu"
        if "steps_per_s" in default
        else max(measured, key=lambda k: measured[k]["steps_per_s"])
    )
    step_s = 1.0 / measured[row_name]["steps_per_s"]
    loader_s = PAPER_BATCH / loader["samples_per_s"]
    validation_s = (PAPER_STEPS // PAPER_VAL_EVERY) * PAPER_VAL_FRAMES / inference["images_per_s"]
    train_s = PAPER_STEPS * max(step_s, loader_s)
    hours = (train_s + validation_s) / 3600
    return {
        "row": row_name,
        "step_s": step_s,
        "loader_batch_s": loader_s,
        "bound_by": "loader" if loader_s > step_s else "step",
        "train_hours": train_s / 3600,
        "validation_hours": validation_s / 3600,
        "hours": hours,
        "target_hours": TARGET_HOURS,
        "met": hours <= TARGET_HOURS,
    }


def run(budget: float = 270.0, dry_run: bool = False, steps: int | None = None) -> dict[str, Any]:
    """The table's rows, the loader rate and the projection (GPU, or a CPU dry run)."""
    import torch

    started = time.perf_counter()
    on_gpu = torch.cuda.is_available() and not dry_run
    result: dict[str, Any] = {"machine": bc.machine_info(), "dry_run": not on_gpu, "rows": {}}
    if not on_gpu:
        result["message"] = (
            "dry run on the CPU (no CUDA device)" if not dry_run else "dry run on the CPU (--dry-run)"
        ) + ": 64x128, batch 2, one step per row, no compilation; not a measurement"
        print(result["message"], flush=True)
    height, width = bench_train.PAPER_SIZE if on_gpu else (64, 128)
    steps = steps or (20 if on_gpu else 1)
    device = torch.device("cuda" if on_gpu else "cpu")
    result["size"] = [height, width]
    settings = gpu_settings()
    result["trainer_gpu"] = settings
    if on_gpu:
        torch.backends.cudnn.benchmark = True  # fixed shapes (as trainer=gpu's benchmark: true)
        result["tf32"] = {
            "matmul": torch.backends.cuda.matmul.allow_tf32,
            "cudnn": torch.backends.cudnn.allow_tf32,
        }
    workers = max(1, (os.cpu_count() or 2) - 1)
    result["loader"] = loader_rate(
        height,
        width,
        PAPER_BATCH if on_gpu else 2,
        workers if on_gpu else 1,
        frames=24 if on_gpu else 4,
        batches=60 if on_gpu else 2,
    )
    result["inference"] = inference_rate(height, width, 8 if on_gpu else 2, device, 10 if on_gpu else 1)
    for batch, name in ROWS:
        label = f"b{batch} {name}"
        kwargs = row_kwargs(name, settings)
        compiled = kwargs.get("compile_nets") or kwargs.get("compile_losses")
        if not on_gpu:
            kwargs.update(compile_nets=False, compile_losses=False, benchmark=None)
            batch = 2
        spent = time.perf_counter() - started
        need = 20.0 + (COMPILE_ALLOWANCE_S if compiled and on_gpu else 0.0)
        if on_gpu and spent + need > budget:
            result["rows"][label] = {"skipped": f"time budget ({spent:.0f} of {budget:.0f} s spent)"}
            print(f"{label}: skipped, {spent:.0f} of {budget:.0f} s spent", flush=True)
            continue
        try:
            result["rows"][label] = bench_train.train_case(
                "d_dis_p",
                height,
                width,
                batch,
                steps=steps,
                warmup=(5 if compiled else 3) if on_gpu else 1,
                preset="tiny",
                accelerator="gpu" if on_gpu else "cpu",
                **kwargs,
            )
        except Exception as err:  # one failing row (e.g. compile without a compiler) must not end the table
            result["rows"][label] = {"error": f"{type(err).__name__}: {err}"}
        if on_gpu:
            torch.cuda.empty_cache()
    result["projection"] = projection(result["rows"], result["loader"], result["inference"])
    result["seconds"] = time.perf_counter() - started
    return result


def tables(result: dict[str, Any]) -> list[bc.Table]:
    h, w = result["size"]
    rows = []
    for label, row in result["rows"].items():
        if "skipped" in row or "error" in row:
            rows.append([label, row.get("skipped") or row.get("error"), *["-"] * 5])
            continue
        rows.append(
            [
                label,
                row["steps_per_s"],
                row["samples_per_s"],
                row.get("overhead"),
                row.get("gpu_peak_mb_full"),
                row["peak_rss_mb_full"],
                row["fit_seconds"],
            ]
        )
    m = result["machine"]
    out = [
        bc.Table(
            f"d_dis_p training at {h}x{w} on {m.get('cuda') or m.get('cpu')} (torch {m.get('torch')})"
            + (" — DRY RUN, not a measurement" if result["dry_run"] else ""),
            [
                "row",
                "steps/s",
                "samples/s",
                "full/bare",
                "GPU peak MB",
                "peak RSS MB",
                "wall s (incl. compile)",
            ],
            rows,
        )
    ]
    loader, inference, proj = result["loader"], result["inference"], result["projection"]
    out.append(
        bc.Table(
            "Loader and validation rates",
            ["what", "value"],
            [
                [
                    f"loader samples/s ({loader['workers']} workers, KITTI-size PNGs -> {h}x{w})",
                    loader["samples_per_s"],
                ],
                [
                    f"DispNet validation images/s ({inference['backend']}, batch {inference['batch']})",
                    inference["images_per_s"],
                ],
            ],
        )
    )
    if "error" not in proj:
        out.append(
            bc.Table(
                f"Projected wall time of the paper recipe ({PAPER_STEPS} iterations, batch {PAPER_BATCH})",
                [
                    "row",
                    "s/step",
                    "loader s/batch",
                    "bound by",
                    "train h",
                    "validation h",
                    "total h",
                    f"<= {TARGET_HOURS} h",
                ],
                [
                    [
                        proj["row"],
                        proj["step_s"],
                        proj["loader_batch_s"],
                        proj["bound_by"],
                        proj["train_hours"],
                        proj["validation_hours"],
                        proj["hours"],
                        "yes" if proj["met"] else "NO",
                    ]
                ],
            )
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=270.0, help="seconds after which rows are skipped")
    parser.add_argument("--dry-run", action="store_true", help="run every code path on the CPU, tiny")
    parser.add_argument("--steps", type=int, default=None, help="timed steps per row")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    usage = bc.Usage()
    result = run(budget=args.budget, dry_run=args.dry_run, steps=args.steps)
    bc.finish(sys.modules[__name__], result, usage, args.json)
    proj = result["projection"]
    if "error" not in proj:
        note = " [DRY RUN, not a measurement]" if result["dry_run"] else ""
        print(
            f"projected wall time of the {PAPER_STEPS}-iteration paper recipe: {proj['hours']:.2f} h "
            f"({proj['bound_by']}-bound; target <= {TARGET_HOURS} h){note}"
        )
    print(f"total {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
