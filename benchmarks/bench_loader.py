"""Data-loader throughput (PNG decode + resize + augmentation) against the training step rate.

What is measured (``loader`` section of ``benchmarks/results.json``), per size (the default synthetic
recipe's 64x128 batch 8 and the paper's 256x512 batch 4):

* ``samples_per_s``: the real training DataLoader of :class:`~undemon.data.datamodule.StereoDataModule`
  (``num_workers`` of ``conf/data/synthetic.yaml`` — recorded — persistent workers, shuffling) over the
  benchmark's synthetic world, each batch then augmented in the main process with the datamodule's own
  ``augment`` (what ``on_after_batch_transfer`` runs on the CPU). The first batch (worker start-up) is
  not timed. ``loader_only_samples_per_s`` is the same without augmentation.
* ``epoch2``: the same for a second epoch over the persistent workers. ``+cache`` runs the same with
  the recipe's decoded-image cache (``data.dataset.cache_mb`` of ``conf/experiment/synthetic.yaml``; the plain
  case sets it to 0): from the second epoch on no PNG is decoded again. Its samples are checked to be
  identical to the uncached ones.
* ``loader_over_step_rate`` (computed by ``run_all.py``, or here with ``--step-rate``): the loader's
  samples/s divided by the ``d_dis_p`` full training step's samples/s at the same size.

The workers run while nothing else does; during training they share the 2 cores with the step, which
``bench_train.py``'s ``+real_loader`` case measures end to end.

    python benchmarks/bench_loader.py [--quick] [--json out.json]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

#: (height, width, batch) of the default synthetic recipe and of the paper.
SIZES = ((64, 128, 8), (256, 512, 4))


def _iterate(loader: Any, augment: Any | None, max_batches: int) -> tuple[float, int, Any]:
    """Time ``max_batches`` batches after the first (untimed); returns (seconds, samples, last batch)."""
    iterator = iter(loader)
    batch = next(iterator)  # worker start-up / first decode, not part of the steady state
    if augment is not None:
        augment(batch)
    samples, started = 0, time.perf_counter()
    for i, batch in enumerate(iterator):
        if augment is not None:
            augment(batch)
        samples += batch["left"].shape[0]
        if i + 1 >= max_batches:
            break
    return time.perf_counter() - started, samples, batch


def loader_case(
    height: int,
    width: int,
    batch_size: int,
    max_batches: int,
    preset: str = "default",
    num_workers: int | None = None,
    cache: bool = False,
    threads: int | None = None,
) -> dict[str, Any]:
    """Loader throughput at one size (a spawned child runs this; the workers are its only children).

    ``cache``: the recipe's ``data.dataset.cache_mb``; otherwise 0 (every image decoded at every use).
    """
    import torch

    from undemon.data.datamodule import StereoDataModule

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    extra = [f"data.num_workers={num_workers}"] if num_workers is not None else []
    if not cache:
        extra.append("data.dataset.cache_mb=0")
    data_cfg, _, _ = bc.data_config(preset, height, width, batch_size, extra=extra)
    dm = StereoDataModule(data_cfg)
    dm.setup("fit")
    dataset = dm.datasets["train"]
    n_batches = min(max_batches, len(dataset) // batch_size - 1)
    loader = dm.train_dataloader()
    result: dict[str, Any] = {
        "size": [height, width],
        "batch": batch_size,
        "num_workers": data_cfg.num_workers,
        "cache_mb": data_cfg.dataset["cache_mb"],
        "train_samples": len(dataset),
        "batches_timed": n_batches,
    }
    seconds, samples, _ = _iterate(loader, dm.augment, n_batches)
    result["samples_per_s"] = samples / seconds
    # Second epoch over the same persistent workers (with the cache: every image decoded already).
    seconds, samples, last = _iterate(loader, dm.augment, n_batches)
    result["epoch2_samples_per_s"] = samples / seconds
    seconds, samples, _ = _iterate(loader, None, n_batches)
    result["loader_only_samples_per_s"] = samples / seconds
    if cache:
        # The cache must not change a sample: one sample read twice through it against an uncached read.
        import dataclasses

        plain = StereoDataModule(dataclasses.replace(data_cfg, dataset={**data_cfg.dataset, "cache_mb": 0.0}))
        plain.setup("fit")
        dataset[0]
        cached, uncached = dataset[0], plain.datasets["train"][0]
        result["identical_samples"] = all(
            torch.equal(cached[k], uncached[k]) for k in ("left", "right", "sources", "sources_right")
        )
    result["augment_ms_per_batch"] = _time_augment(dm, last)
    del loader  # shuts the persistent workers down, so their peak RSS is reported to us
    import gc

    gc.collect()
    time.sleep(0.5)
    result["peak_rss_mb_main"] = round(bc.peak_rss_mb(), 1)
    # Without workers there is no worker process (RUSAGE_CHILDREN would report unrelated children).
    result["peak_rss_mb_worker"] = round(bc.children_peak_rss_mb(), 1) if data_cfg.num_workers else None
    return result


def _time_augment(dm: Any, batch: dict[str, Any]) -> float:
    """Median milliseconds of the datamodule's augmentation on one batch (main process)."""
    return bc.time_calls(lambda: dm.augment(batch), repeats=5, warmup=1).median * 1e3


def run(
    quick: bool = False, repeats: int | None = None, step_rates: dict[str, float] | None = None
) -> dict[str, Any]:
    """Every size, without and with the recipe's image cache; ``step_rates`` (samples/s per size key)
    adds the ``loader_over_step_rate`` ratios."""
    import torch

    threads = torch.get_num_threads()
    preset = "tiny" if quick else "default"
    sizes = ((64, 128, 2),) if quick else SIZES
    max_batches = repeats or (2 if quick else 30)
    cases: dict[str, Any] = {}
    for h, w, b in sizes:
        key = f"{h}x{w}b{b}"
        common = {"height": h, "width": w, "batch_size": b, "max_batches": max_batches, "preset": preset}
        if quick:
            # No workers in the smoke run: forking workers from the test process is slow and pointless.
            common["num_workers"] = 0
        cases[key] = bc.run_isolated("bench_loader:loader_case", inline=quick, threads=threads, **common)
        cases[key + "+cache"] = bc.run_isolated(
            "bench_loader:loader_case", inline=quick, threads=threads, cache=True, **common
        )
    h, w, b = sizes[0]
    # The recipe's size is the headline (loader_over_step_rate); the paper's size is reported beside it.
    result: dict[str, Any] = {"cases": cases, "headline_case": f"{h}x{w}b{b}"}
    if step_rates:
        add_step_ratios(result, step_rates)
    return result


def add_step_ratios(result: dict[str, Any], step_rates: dict[str, float]) -> None:
    """``loader_over_step_rate`` per case from the full-step samples/s of the same size."""
    for key, case in result["cases"].items():
        size_key = key.split("+")[0]
        h_w = size_key.split("b")[0]
        rate = next((r for k, r in step_rates.items() if k.startswith(h_w)), None)
        if "error" not in case and rate:
            case["step_samples_per_s"] = rate
            case["loader_over_step_rate"] = case["samples_per_s"] / rate
            case["epoch2_over_step_rate"] = case["epoch2_samples_per_s"] / rate


def tables(result: dict[str, Any]) -> list[bc.Table]:
    rows = []
    for key, case in result["cases"].items():
        if "error" in case:
            print(f"{key}: {case['error'].splitlines()[0]}")
            rows.append([key, "error", *["-"] * 9])
            continue
        rows.append(
            [
                key,
                case["num_workers"],
                case["cache_mb"],
                case["samples_per_s"],
                case["epoch2_samples_per_s"],
                case["loader_only_samples_per_s"],
                case["augment_ms_per_batch"],
                case.get("step_samples_per_s"),
                case.get("loader_over_step_rate"),
                f"{case['peak_rss_mb_main']} / {case['peak_rss_mb_worker']}",
            ]
        )
    header = ["case", "workers", "cache MB", "samples/s", "epoch 2", "no aug", "aug ms/batch"]
    return [
        bc.Table(
            "Data loader (decode + resize in workers, augmentation in the main process)",
            [*header, "step samples/s", "loader/step", "RSS main / worker MB"],
            rows,
        )
    ]


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument(
        "--step-rate",
        action="append",
        default=[],
        metavar="SIZE=SAMPLES_PER_S",
        help="d_dis_p full-step samples/s for a size, e.g. 64x128=40 (else taken from results.json)",
    )
    args = parser.parse_args()
    usage = bc.Usage()
    rates = {k: float(v) for k, v in (item.split("=") for item in args.step_rate)}
    if not rates:
        rates = step_rates_from(bc.read_json(bc.DEFAULT_RESULTS).get("train", {}))
    result = run(quick=args.quick, repeats=args.repeats, step_rates=rates)
    bc.finish(sys.modules[__name__], result, usage, args.json)


def step_rates_from(train: dict[str, Any]) -> dict[str, float]:
    """``{"HxW": samples/s}`` of the plain ``d_dis_p`` full-step cases of a ``train`` section."""
    rates = {}
    for key, case in train.get("cases", {}).items():
        if key.startswith("d_dis_p@") and "+" not in key and "samples_per_s" in case:
            rates[key.split("@")[1]] = float(case["samples_per_s"])
    return rates


if __name__ == "__main__":
    main()
