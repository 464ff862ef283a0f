"""Network cost and DispNet inference speed against the machine's own float32 matmul FLOP/s.

Figures (``nets`` section of ``benchmarks/results.json``):

* ``nets.<net>``: parameters and forward FLOPs at 256x512, batch 1 (``torch.utils.flop_counter``; a
  multiply-add counts as 2 FLOPs, only convolutions and matmuls are counted).
* ``matmul``: float32 (and, for reference, bfloat16) ``torch.mm`` of large square matrices, best of
  several, with the thread count the inference cases use. This is the practical peak the issue's
  ``dispnet_matmul_fraction`` is measured against.
* ``inference.<variant>.b<batch>``: DispNet latency (median), throughput (images/s from the median)
  and achieved FLOP/s (from the best time, like the matmul figure) at 256x512 for every variant:
  eager ``no_grad``, ``inference_mode``, ``channels_last``, bf16 autocast, ``torch.compile``.
* ``dispnet_matmul_fraction``: achieved FLOP/s of the best variant / fp32 matmul FLOP/s. A bf16 variant
  can exceed 1 on CPUs with bf16 matrix units (AMX); ``fraction_of_same_dtype_matmul`` then compares
  it with the bf16 matmul instead.

Each variant runs in its own spawned process (:func:`bench_common.run_isolated`), so its peak RSS is its
own and a compile cache does not leak into the eager figures.

    python benchmarks/bench_nets.py [--quick] [--variants eager,channels_last,...] [--json out.json]
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

#: Variants in table order: (name, channels_last, autocast dtype, compile, grad mode).
VARIANTS: dict[str, dict[str, Any]] = {
    "eager_no_grad": {"channels_last": False, "bf16": False, "compile": False, "mode": "no_grad"},
    "inference_mode": {"channels_last": False, "bf16": False, "compile": False, "mode": "inference"},
    "channels_last": {"channels_last": True, "bf16": False, "compile": False, "mode": "inference"},
    "bf16_autocast": {"channels_last": False, "bf16": True, "compile": False, "mode": "inference"},
    "bf16_channels_last": {"channels_last": True, "bf16": True, "compile": False, "mode": "inference"},
    "compile_channels_last": {"channels_last": True, "bf16": False, "compile": True, "mode": "inference"},
    "compile_bf16_channels_last": {"channels_last": True, "bf16": True, "compile": True, "mode": "inference"},
}
FULL_SIZE = (256, 512)
QUICK_SIZE = (64, 128)


# ------------------------------------------------------------------------------- model statistics
def net_statistics(height: int, width: int, num_frames: int = 3) -> dict[str, Any]:
    """Parameters and forward FLOPs (batch 1) of the three nets at ``height x width``."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from undemon.nets import DISNet, DispNet, PoseNet

    nets = {
        "dispnet": (DispNet(), 3),
        "disnet": (DISNet(), 4),
        "posenet": (PoseNet(num_frames, height, width), 3 * num_frames),
    }
    out: dict[str, Any] = {}
    for name, (net, channels) in nets.items():
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            net(torch.rand(1, channels, height, width))
        per_op = {
            str(op).replace("aten.", ""): int(n) for op, n in counter.get_flop_counts()["Global"].items()
        }
        out[name] = {
            "params": sum(p.numel() for p in net.parameters()),
            "gflops": counter.get_total_flops() / 1e9,
            "gflops_by_op": {k: v / 1e9 for k, v in per_op.items()},
            "input": [1, channels, height, width],
        }
    return out


# ---------------------------------------------------------------------------------------- matmul
def matmul_case(sizes: list[int], repeats: int, threads: int | None = None) -> dict[str, Any]:
    """Best float32 / bfloat16 ``torch.mm`` FLOP/s over ``sizes`` (a spawned child runs this)."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    out: dict[str, Any] = {"threads": torch.get_num_threads(), "by_size": {}}
    for dtype_name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        best = 0.0
        for n in sizes:
            a = torch.randn(n, n).to(dtype)
            b = torch.randn(n, n).to(dtype)
            timing = bc.time_calls(lambda a=a, b=b: torch.mm(a, b), repeats=repeats, warmup=1)
            gflops = 2 * n**3 / timing.best / 1e9
            out["by_size"][f"{dtype_name}_{n}"] = {"gflops": gflops, **timing.summary()}
            best = max(best, gflops)
        out[f"{dtype_name}_gflops"] = best
    return out


# ------------------------------------------------------------------------------------- inference
def inference_case(
    variant: str,
    batches: list[int],
    height: int,
    width: int,
    repeats: int,
    gflops_per_image: float,
    threads: int | None = None,
) -> dict[str, Any]:
    """Time one DispNet variant at each batch size (a spawned child runs this)."""
    import torch

    from undemon.nets import DispNet

    if threads:
        torch.set_num_threads(threads)
    spec = VARIANTS[variant]
    torch.manual_seed(0)
    net = DispNet().eval()
    memory_format = torch.channels_last if spec["channels_last"] else torch.contiguous_format
    net = net.to(memory_format=memory_format)
    model: Any = net
    compile_seconds = None
    if spec["compile"]:
        model = torch.compile(net)

    def grad_context() -> Any:
        return torch.inference_mode() if spec["mode"] == "inference" else torch.no_grad()

    def autocast() -> Any:
        if spec["bf16"]:
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    out: dict[str, Any] = {"variant": variant, **spec, "threads": torch.get_num_threads()}
    reference_net = DispNet().eval() if spec["bf16"] or spec["compile"] else None
    if reference_net is not None:
        reference_net.load_state_dict(net.state_dict())
    for batch in batches:
        x = torch.rand(batch, 3, height, width).to(memory_format=memory_format)

        def run(x: Any = x) -> Any:
            with grad_context(), autocast():
                return model(x)

        if spec["compile"] and compile_seconds is None:
            started = time.perf_counter()
            run()  # first call compiles; later batch sizes may recompile, which the warm-up absorbs
            compile_seconds = time.perf_counter() - started
        timing = bc.time_calls(run, repeats=repeats, warmup=1)
        case: dict[str, Any] = {
            **timing.summary(),
            "latency_ms": timing.median * 1e3,
            "images_per_s": batch / timing.median,
            "achieved_gflops": gflops_per_image * batch / timing.best,
            "peak_rss_mb": round(bc.peak_rss_mb(), 1),
        }
        if reference_net is not None:
            # How far the fast variant's finest disparity is from the fp32 eager one (fraction of width).
            with torch.no_grad():
                ref = reference_net(x.contiguous())[0]
            case["max_abs_diff_vs_fp32"] = float((run()[0].float() - ref).abs().max())
        out[f"b{batch}"] = case
    out["compile_seconds"] = compile_seconds
    return out


# -------------------------------------------------------------------------------------------- run
def run(quick: bool = False, repeats: int | None = None, variants: list[str] | None = None) -> dict[str, Any]:
    """All figures of this topic; returns the ``nets`` results section (see the module docstring)."""
    height, width = QUICK_SIZE if quick else FULL_SIZE
    repeats = repeats or (1 if quick else 5)
    sizes = [256] if quick else [2048, 4096]
    batches = [1] if quick else [1, 8]
    chosen = variants or (["eager_no_grad", "bf16_autocast"] if quick else list(VARIANTS))

    import torch

    threads = torch.get_num_threads()
    stats = net_statistics(height, width)
    gflops = stats["dispnet"]["gflops"]

    # Matmul before and after the inference cases: a figure taken under a changing load would
    # otherwise be compared with a peak measured at another moment; the best of both is used.
    matmul = bc.run_isolated(
        "bench_nets:matmul_case", inline=quick, sizes=sizes, repeats=max(repeats, 3), threads=threads
    )
    inference: dict[str, Any] = {}
    for variant in chosen:
        inference[variant] = bc.run_isolated(
            "bench_nets:inference_case",
            inline=quick,
            variant=variant,
            batches=batches,
            height=height,
            width=width,
            repeats=repeats,
            gflops_per_image=gflops,
            threads=threads,
        )
    matmul_after = bc.run_isolated(
        "bench_nets:matmul_case", inline=quick, sizes=sizes, repeats=max(repeats, 3), threads=threads
    )
    peak = {
        key: max(matmul.get(key) or 0.0, matmul_after.get(key) or 0.0) or None
        for key in ("fp32_gflops", "bf16_gflops")
    }

    best_name, best_case = None, None
    for variant, result in inference.items():
        for batch_key, case in result.items():
            if not batch_key.startswith("b") or not isinstance(case, dict):
                continue
            case["fraction_of_fp32_matmul"] = bc.ratio(case["achieved_gflops"], peak["fp32_gflops"])
            same = peak["bf16_gflops"] if result.get("bf16") else peak["fp32_gflops"]
            case["fraction_of_same_dtype_matmul"] = bc.ratio(case["achieved_gflops"], same)
            if best_case is None or case["achieved_gflops"] > best_case["achieved_gflops"]:
                best_name, best_case = f"{variant}/{batch_key}", case

    fp32_best = None
    for variant in ("eager_no_grad", "inference_mode", "channels_last", "compile", "compile_channels_last"):
        for batch_key, case in inference.get(variant, {}).items():
            if batch_key.startswith("b") and isinstance(case, dict):
                if fp32_best is None or case["achieved_gflops"] > fp32_best[1]["achieved_gflops"]:
                    fp32_best = (f"{variant}/{batch_key}", case)

    return {
        "size": [height, width],
        "nets": stats,
        "matmul": {"before": matmul, "after": matmul_after, **peak},
        "inference": inference,
        "dispnet_gflops_per_image": gflops,
        "dispnet_matmul_fraction": best_case["fraction_of_fp32_matmul"] if best_case else None,
        "dispnet_matmul_fraction_config": best_name,
        "dispnet_fp32_matmul_fraction": fp32_best[1]["fraction_of_fp32_matmul"] if fp32_best else None,
        "dispnet_fp32_matmul_fraction_config": fp32_best[0] if fp32_best else None,
    }


def print_tables(result: dict[str, Any]) -> None:
    """The topic's tables (nets, matmul, DispNet inference)."""
    h, w = result["size"]
    bc.print_table(
        f"Networks at {h}x{w} (batch 1, forward)",
        ["net", "params (M)", "GFLOPs"],
        [[name, s["params"] / 1e6, s["gflops"]] for name, s in result["nets"].items()],
    )
    mm = result["matmul"]
    bc.print_table(
        f"torch.mm peak ({mm['before'].get('threads')} threads, best of before/after)",
        ["dtype", "GFLOP/s"],
        [["fp32", mm.get("fp32_gflops")], ["bf16", mm.get("bf16_gflops")]],
    )
    rows = []
    for variant, res in result["inference"].items():
        if "error" in res:
            rows.append([variant, "error", "-", "-", "-", "-", "-", "-"])
            continue
        for key, case in res.items():
            if key.startswith("b") and isinstance(case, dict):
                rows.append(
                    [
                        variant,
                        key[1:],
                        case["latency_ms"],
                        case["images_per_s"],
                        case["achieved_gflops"],
                        case.get("fraction_of_fp32_matmul"),
                        case.get("max_abs_diff_vs_fp32"),
                        case["peak_rss_mb"],
                    ]
                )
    bc.print_table(
        f"DispNet inference at {h}x{w} ({result['dispnet_gflops_per_image']:.2f} GFLOPs/image)",
        ["variant", "batch", "latency ms", "img/s", "GFLOP/s", "÷ fp32 mm", "max|Δ| vs fp32", "peak RSS MB"],
        rows,
    )
    for variant, res in result["inference"].items():
        if "error" in res:
            print(f"{variant}: {res['error'].splitlines()[0]}")
    print(
        f"dispnet_matmul_fraction = {bc.fmt(result['dispnet_matmul_fraction'])} "
        f"({result['dispnet_matmul_fraction_config']}); fp32 only: "
        f"{bc.fmt(result['dispnet_fp32_matmul_fraction'])} "
        f"({result['dispnet_fp32_matmul_fraction_config']})\n"
    )


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument("--variants", default=None, help=f"comma-separated subset of {', '.join(VARIANTS)}")
    args = parser.parse_args()
    variants = args.variants.split(",") if args.variants else None
    result = run(quick=args.quick, repeats=args.repeats, variants=variants)
    result["command"] = bc.command_line()
    print_tables(result)
    if args.json:
        bc.write_json_atomic(args.json, result)


if __name__ == "__main__":
    main()
