"""One-GPU table: the paper recipe's training steps/s at 256x512, batch 4 and 8, fp32 vs bf16, eager vs
``torch.compile``, plus DispNet inference — in under 5 minutes. Run through ``benchmarks/gpu.sh``.

Every training row is :func:`bench_train.train_case` (the real Lightning loop with augmentation, all
losses, backward, Adam and logging; one decoded batch of the synthetic world fed from host memory and
transferred every step, as a loader's batches are) on ``cuda:0``, with the bare-nets comparison and
``torch.cuda.max_memory_allocated``. Rows run in one process, cheapest first; once ``--budget`` seconds
are spent the remaining rows are skipped with a message, so the script always finishes in time.

Without a CUDA device the GPU rows are skipped with a message and one CPU reference row (fp32 eager,
256x512 batch 4, two steps) is measured instead, so the script still runs end to end.

    python benchmarks/bench_gpu.py [--budget 270] [--quick] [--json out.json]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc
import bench_train

#: (batch, precision, compile) in running order: eager rows first (cheap), compiled rows last.
GPU_ROWS: tuple[tuple[int, str, bool], ...] = (
    (4, "32-true", False),
    (8, "32-true", False),
    (4, "bf16-mixed", False),
    (8, "bf16-mixed", False),
    (8, "bf16-mixed", True),
    (8, "32-true", True),
    (4, "bf16-mixed", True),
    (4, "32-true", True),
)
#: A compiled row needs roughly this long for compilation on a current GPU box (measured on none yet:
#: a conservative guess); a row is only started when the budget still covers it.
COMPILE_ALLOWANCE_S = 60.0


def _label(row: tuple[int, str, bool]) -> str:
    batch, precision, compiled = row
    dtype = "bf16" if precision.startswith("bf16") else "fp32"
    return f"gpu b{batch} {dtype} {'compile' if compiled else 'eager'}"


def gpu_inference(height: int, width: int, repeats: int) -> dict[str, Any]:
    """DispNet inference on the GPU: fp32 and bf16 autocast, batch 1 and 8, ``inference_mode``."""
    import torch

    from undemon.nets import DispNet

    net = DispNet().cuda().eval().to(memory_format=torch.channels_last)
    out: dict[str, Any] = {}
    for dtype_name, dtype in (("fp32", None), ("bf16", torch.bfloat16)):
        for batch in (1, 8):
            x = torch.rand(batch, 3, height, width, device="cuda").to(memory_format=torch.channels_last)

            def run(x: Any = x, dtype: Any = dtype) -> None:
                with torch.inference_mode(), torch.autocast("cuda", dtype=dtype, enabled=dtype is not None):
                    net(x)
                torch.cuda.synchronize()

            timing = bc.time_calls(run, repeats=repeats, warmup=3)
            out[f"{dtype_name}_b{batch}"] = {
                "latency_ms": timing.median * 1e3,
                "images_per_s": batch / timing.median,
            }
    return out


def run(budget: float = 270.0, quick: bool = False, steps: int | None = None) -> dict[str, Any]:
    """The table's rows (GPU, or the CPU reference row without one)."""
    import torch

    started = time.perf_counter()
    height, width = (64, 128) if quick else bench_train.PAPER_SIZE
    # The tiny world: generated in seconds on a fresh GPU box, and the step time does not depend on
    # what the images show (first_batch repeats its 4 training samples to fill a batch).
    preset = "tiny"
    steps = steps or (2 if quick else 20)
    result: dict[str, Any] = {"machine": bc.machine_info(), "size": [height, width], "rows": {}}
    if not torch.cuda.is_available():
        batch = 2 if quick else 4
        result["message"] = f"no CUDA device: GPU rows skipped; CPU reference row (fp32 eager, batch {batch})"
        print(result["message"], flush=True)
        for label in map(_label, GPU_ROWS):
            result["rows"][label] = {"skipped": "no CUDA device"}
        result["rows"][f"cpu b{batch} fp32 eager"] = bench_train.train_case(
            "d_dis_p", height, width, batch, steps=2, warmup=1, preset=preset
        )
        result["seconds"] = time.perf_counter() - started
        return result

    torch.backends.cudnn.benchmark = True  # fixed shapes: let cuDNN pick the fastest kernels once
    result["tf32"] = {
        "matmul": torch.backends.cuda.matmul.allow_tf32,
        "cudnn": torch.backends.cudnn.allow_tf32,
    }
    result["inference"] = gpu_inference(height, width, repeats=5 if quick else 20)
    for batch, precision, compiled in GPU_ROWS:
        if quick and batch == 8:
            continue
        label = _label((batch, precision, compiled))
        spent = time.perf_counter() - started
        need = 20.0 + (COMPILE_ALLOWANCE_S if compiled else 0.0)
        if spent + need > budget:
            result["rows"][label] = {"skipped": f"time budget ({spent:.0f} of {budget:.0f} s spent)"}
            print(f"{label}: skipped, {spent:.0f} of {budget:.0f} s spent", flush=True)
            continue
        try:
            result["rows"][label] = bench_train.train_case(
                "d_dis_p",
                height,
                width,
                batch if not quick else 2,
                steps=steps,
                warmup=5 if compiled else 3,
                preset=preset,
                precision=precision,
                accelerator="gpu",
                compile_nets=compiled,
                channels_last=False,
            )
        except Exception as err:  # one failing row (e.g. compile without a compiler) must not end the table
            result["rows"][label] = {"error": f"{type(err).__name__}: {err}"}
        torch.cuda.empty_cache()
    result["seconds"] = time.perf_counter() - started
    return result


def print_tables(result: dict[str, Any]) -> None:
    h, w = result["size"]
    rows = []
    for label, row in result["rows"].items():
        if "skipped" in row or "error" in row:
            rows.append([label, row.get("skipped") or row.get("error"), "-", "-", "-", "-", "-"])
            continue
        rows.append(
            [
                label,
                row["steps_per_s"],
                row["samples_per_s"],
                row["full"]["median_s"] * 1e3,
                row.get("overhead"),
                row.get("gpu_peak_mb_full"),
                row["fit_seconds"],
            ]
        )
    m = result["machine"]
    bc.print_table(
        f"d_dis_p training at {h}x{w} on {m.get('cuda') or m.get('cpu')} (torch {m.get('torch')})",
        ["row", "steps/s", "samples/s", "step ms", "full/bare", "GPU peak MB", "wall s (incl. compile)"],
        rows,
    )
    if result.get("inference"):
        bc.print_table(
            f"DispNet inference at {h}x{w} (channels_last, inference_mode)",
            ["case", "latency ms", "img/s"],
            [[k, v["latency_ms"], v["images_per_s"]] for k, v in result["inference"].items()],
        )
    print(f"total {result['seconds']:.0f} s")


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=270.0, help="seconds after which rows are skipped")
    args = parser.parse_args()
    result = run(budget=args.budget, quick=args.quick, steps=args.repeats)
    result["command"] = bc.command_line()
    print_tables(result)
    if args.json:
        bc.write_json_atomic(args.json, result)


if __name__ == "__main__":
    main()
