"""Network cost, and DispNet inference through the product's backends against each dtype's matmul peak.

Figures (``nets`` section of ``benchmarks/results.json``):

* ``nets.<net>``: parameters and forward FLOPs at 256x512, batch 1 (``torch.utils.flop_counter``; a
  multiply-add counts as 2 FLOPs, only convolutions and matmuls are counted).
* ``inference.<variant>``: DispNet at 256x512, batch 1 and 8, run exactly as ``eval.py`` and
  ``predict.py`` run it — :func:`undemon.inference.prepare_dispnet` with a backend and a precision
  (``<backend>/<precision>``), plus ``plain`` (the module called as it is: NCHW, ``no_grad``, what one
  would write by hand). Per batch: median latency, images/s, achieved GFLOP/s (from the best time) and
  the deviation of the finest disparity from the plain float32 network; per variant the build time
  (tracing, export or compilation) and peak RSS.
* ``matmul`` inside every case: the best GEMM FLOP/s of the case's own dtype (float32 or bfloat16;
  2048² and 4096²; ``torch.mm`` and oneDNN's GEMM as a 1x1 convolution, `matmul_peak`), measured in
  the same process just before and after the DispNet timings (best of both), so the fraction compares
  two figures taken under the same conditions.
* ``dispnet_fp32_fraction`` / ``dispnet_bf16_fraction``: what ``backend=auto`` achieves in float32 at
  batch 1 (bfloat16 at batch 8) ÷ that case's own-dtype GEMM peak (``*_config`` names the variant and
  batch); ``*_best`` the best of all variants of that dtype at either batch.
  ``default_backend`` (``default_backend_bf16``) is what ``backend=auto`` runs on this CPU in float32
  (bfloat16).

Each variant runs in its own spawned process (:func:`bench_common.run_isolated`), so its peak RSS is its
own and a compile cache does not leak into another variant.

    python benchmarks/bench_nets.py [--quick] [--variants jit/32-true,eager/bf16-mixed] [--json out.json]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

#: Variants measured by default, in table order: ``plain`` and ``<backend>/<precision>``.
VARIANTS: tuple[str, ...] = (
    "plain",
    "eager/32-true",
    "jit/32-true",
    "onnxruntime/32-true",
    "compile/32-true",
    "eager/bf16-mixed",
    "jit/bf16-mixed",
    "compile/bf16-mixed",
)
QUICK_VARIANTS: tuple[str, ...] = ("plain", "eager/32-true", "jit/32-true", "eager/bf16-mixed")
FULL_SIZE = (256, 512)
QUICK_SIZE = (64, 128)
BATCHES = (1, 8)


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
        out[name] = {
            "params": sum(p.numel() for p in net.parameters()),
            "gflops": counter.get_total_flops() / 1e9,
            "input": [1, channels, height, width],
        }
    return out


# ---------------------------------------------------------------------------------------- matmul
def matmul_peak(dtype: Any, sizes: tuple[int, ...], repeats: int) -> dict[str, Any]:
    """Best GEMM GFLOP/s of ``dtype`` (this process's threads) over square sizes ``n`` of ``sizes``.

    Two GEMMs are timed: ``torch.mm`` of two ``n x n`` matrices (BLAS: MKL on x86) and oneDNN's, as the
    1x1 convolution of a channels-last ``1,n,64,64`` input by ``n,n,1,1`` weights (``4096 x n x n``); the
    peak is the better of the two. On some CPUs the BLAS path is far from the hardware (MKL on AMD runs
    float32 at about half of oneDNN's rate here), and a peak that DispNet's oneDNN convolutions exceed
    would make the fraction meaningless.
    """
    import torch
    import torch.nn.functional as F

    by_size, onednn = {}, {}
    for n in sizes:
        a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
        timing = bc.time_calls(lambda a=a, b=b: torch.mm(a, b), repeats=repeats, warmup=1)
        by_size[str(n)] = 2 * n**3 / timing.best / 1e9
        x = torch.randn(1, n, 64, 64).to(dtype).contiguous(memory_format=torch.channels_last)
        w = torch.randn(n, n, 1, 1).to(dtype)
        with torch.no_grad():
            timing = bc.time_calls(lambda x=x, w=w: F.conv2d(x, w), repeats=repeats, warmup=1)
        onednn[str(n)] = 2 * 64 * 64 * n * n / timing.best / 1e9
    return {"gflops": max(*by_size.values(), *onednn.values()), "by_size": by_size, "onednn_by_size": onednn}


# ------------------------------------------------------------------------------------- inference
def inference_case(
    variant: str,
    height: int,
    width: int,
    repeats: int,
    gflops_per_image: float,
    batches: tuple[int, ...] = BATCHES,
    mm_sizes: tuple[int, ...] = (2048, 4096),
    threads: int | None = None,
) -> dict[str, Any]:
    """One DispNet variant at each batch size, between two own-dtype matmul peaks (a spawned child)."""
    import torch

    from undemon.inference import prepare_dispnet
    from undemon.nets import DispNet

    if threads:
        torch.set_num_threads(threads)
    backend, _, precision = variant.partition("/")
    precision = precision or "32-true"
    dtype = torch.bfloat16 if precision == "bf16-mixed" else torch.float32
    torch.manual_seed(0)
    # The synthetic recipe's disparity bound: the backends' bf16 check compares against the plain net,
    # and an untrained one under 0.3 spreads 3x wider than trained nets do (tests/test_inference.py).
    reference = DispNet(max_disp=0.1).eval()
    net = DispNet(max_disp=0.1).eval()
    net.load_state_dict(reference.state_dict())
    cpu = torch.device("cpu")

    peak_before = matmul_peak(dtype, mm_sizes, repeats=3)
    started = time.perf_counter()
    if backend == "plain":
        model: Any = net
    else:
        model = prepare_dispnet(net, cpu, backend, precision, size=(height, width))
    build_seconds = time.perf_counter() - started
    out: dict[str, Any] = {
        "variant": variant,
        "backend": backend,
        "precision": precision,
        "threads": torch.get_num_threads(),
        "build_seconds": build_seconds,
    }
    for batch in batches:
        x = torch.rand(batch, 3, height, width)

        def run(x: Any = x) -> Any:
            with torch.no_grad():
                return model(x)[0]

        started = time.perf_counter()
        run()  # a backend that specialises on the shape builds here (tracing, compiling)
        first_call = time.perf_counter() - started
        timing = bc.time_calls(run, repeats=repeats, warmup=1)
        with torch.no_grad():
            diff = float((run().float() - reference(x)[0]).abs().max())
        out[f"b{batch}"] = {
            **timing.summary(),
            "first_call_s": first_call,
            "latency_ms": timing.median * 1e3,
            "images_per_s": batch / timing.median,
            "achieved_gflops": gflops_per_image * batch / timing.best,
            "max_abs_diff_vs_fp32": diff,
        }
    peak_after = matmul_peak(dtype, mm_sizes, repeats=3)
    peak = max(peak_before["gflops"], peak_after["gflops"])
    out["matmul"] = {
        "dtype": str(dtype).removeprefix("torch."),
        "before": peak_before,
        "after": peak_after,
        "gflops": peak,
    }
    for batch in batches:
        out[f"b{batch}"]["fraction_of_matmul"] = out[f"b{batch}"]["achieved_gflops"] / peak
    out["peak_rss_mb"] = round(bc.peak_rss_mb(), 1)
    return out


# -------------------------------------------------------------------------------------------- run
def run(quick: bool = False, repeats: int | None = None, variants: list[str] | None = None) -> dict[str, Any]:
    """All figures of this topic; returns the ``nets`` results section (see the module docstring)."""
    import torch

    from undemon.inference import resolve_backend

    height, width = QUICK_SIZE if quick else FULL_SIZE
    repeats = repeats or (1 if quick else 5)
    cpu = torch.device("cpu")
    auto = {p: resolve_backend("auto", cpu, precision=p) for p in ("32-true", "bf16-mixed")}
    # The headline fractions are those of the auto backends: measured even in a smoke run.
    auto_variants = [f"{backend}/{p}" for p, backend in auto.items()]
    chosen = variants or list(dict.fromkeys([*(QUICK_VARIANTS if quick else VARIANTS), *auto_variants]))
    batches = (1, 2) if quick else BATCHES
    threads = torch.get_num_threads()
    stats = net_statistics(height, width)
    gflops = stats["dispnet"]["gflops"]
    inference = {
        variant: bc.run_isolated(
            "bench_nets:inference_case",
            inline=quick,
            variant=variant,
            height=height,
            width=width,
            repeats=repeats,
            gflops_per_image=gflops,
            batches=batches,
            mm_sizes=(256,) if quick else (2048, 4096),
            threads=threads,
        )
        for variant in chosen
    }
    result: dict[str, Any] = {
        "size": [height, width],
        "nets": stats,
        "inference": inference,
        "dispnet_gflops_per_image": gflops,
        "default_backend": auto["32-true"],
        "default_backend_bf16": auto["bf16-mixed"],
    }
    # The headline figures are what backend=auto runs (eval.py, predict.py), at the batch per
    # dtype; the best variant of each dtype is reported beside them.
    for precision, batch, key in (
        ("32-true", 1, "dispnet_fp32_fraction"),
        ("bf16-mixed", 8, "dispnet_bf16_fraction"),
    ):
        variant = f"{auto[precision]}/{precision}"
        measured = inference.get(variant, {})
        batch = batch if f"b{batch}" in measured else max(batches)
        result[key] = measured.get(f"b{batch}", {}).get("fraction_of_matmul")
        result[f"{key}_config"] = f"{variant} b{batch}"
        best = best_case(inference, precision)
        result[f"{key}_best"] = best[1]["fraction_of_matmul"] if best else None
        result[f"{key}_best_config"] = best[0] if best else None
    return result


def best_case(inference: dict[str, Any], precision: str) -> tuple[str, dict[str, Any]] | None:
    """``("variant/bB", case)`` of the highest achieved FLOP/s among the variants of ``precision``
    (``plain`` counts as float32)."""
    best: tuple[str, dict[str, Any]] | None = None
    for variant, result in inference.items():
        if result.get("precision") != precision:
            continue
        for key, case in result.items():
            if key.startswith("b") and isinstance(case, dict) and "fraction_of_matmul" in case:
                if best is None or case["achieved_gflops"] > best[1]["achieved_gflops"]:
                    best = (f"{variant} b{key[1:]}", case)
    return best


def tables(result: dict[str, Any]) -> list[bc.Table]:
    """The topic's tables (nets, DispNet inference)."""
    h, w = result["size"]
    nets = bc.Table(
        f"Networks at {h}x{w} (batch 1, forward)",
        ["net", "params", "GFLOPs"],
        [[name, s["params"], s["gflops"]] for name, s in result["nets"].items()],
    )
    rows = []
    for variant, res in result["inference"].items():
        if "error" in res:
            rows.append([variant, "error: " + res["error"].splitlines()[0][:60], *["-"] * 8])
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
                        res["matmul"]["gflops"],
                        case["fraction_of_matmul"],
                        case["max_abs_diff_vs_fp32"],
                        res["build_seconds"] + case["first_call_s"],
                        res["peak_rss_mb"],
                    ]
                )
    fractions = ", ".join(
        f"{dtype} fraction {bc.format_significant(result[key])} ({result[key + '_config']})"
        for dtype, key in (("fp32", "dispnet_fp32_fraction"), ("bf16", "dispnet_bf16_fraction"))
    )
    inference = bc.Table(
        f"DispNet inference at {h}x{w} ({result['dispnet_gflops_per_image']:.1f} GFLOPs/image; "
        f"backend=auto on this CPU: {result['default_backend']}, "
        f"bf16 {result.get('default_backend_bf16')}; "
        f"{fractions})",
        [
            "variant",
            "batch",
            "latency ms",
            "img/s",
            "GFLOP/s",
            "own-dtype GEMM peak GFLOP/s",
            "fraction",
            "max abs diff vs fp32",
            "build s",
            "peak RSS MB",
        ],
        rows,
    )
    return [nets, inference]


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument("--variants", default=None, help=f"comma-separated subset of {','.join(VARIANTS)}")
    args = parser.parse_args()
    usage = bc.Usage()
    variants = args.variants.split(",") if args.variants else None
    result = run(quick=args.quick, repeats=args.repeats, variants=variants)
    bc.finish(sys.modules[__name__], result, usage, args.json)


if __name__ == "__main__":
    main()
