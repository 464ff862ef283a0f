"""Learning per CPU-second: how much training CPU time the default recipe needs to first reach a
validation abs rel of half the train-set-mean baseline, read from real runs' validation curves.

    python benchmarks/time_to_quality.py RUN_DIR [RUN_DIR ...] --commit SHA [--factor 0.5] [--out FILE]

Each RUN_DIR is a ``train.py`` run folder (e.g. ``python train.py seed=S num_threads=1
trainer.val_check_interval=50``; validating more often than the recipe's 200 steps only makes the curve
finer). Read from it: ``val/abs_rel`` and the :class:`~undemon.callbacks.RunClock` scalars
``time/cpu_seconds`` and ``time/validation_cpu_seconds`` from ``tensorboard/``, and the seed and the
train-set-mean baseline (``baseline.abs_rel``, the test split's) from ``metrics.json``. A run's figure
is the training CPU-seconds (every CPU-second of the fit, loader workers included, less those spent in
validations) at its first validation with ``val/abs_rel <= factor x baseline``; ``time_to_quality`` is
the median over the runs (a run that never gets there counts as infinitely slow). Written into
``--out`` (default ``benchmarks/results.json``, merged: the other figures stay) with every run's
numbers, the commit the runs were made with and this command; not measured by ``run_all.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

TAGS = ("val/abs_rel", "time/cpu_seconds", "time/validation_cpu_seconds")


def scalars(run_dir: Path, tags: tuple[str, ...] = TAGS) -> dict[str, dict[int, float]]:
    """``{tag: {step: value}}`` from the run's TensorBoard event files (a step logged twice keeps its
    last value, as a resumed run rewrites it)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    found: dict[str, dict[int, float]] = {tag: {} for tag in tags}
    for path in sorted((run_dir / "tensorboard").glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in set(tags) & set(acc.Tags()["scalars"]):
            found[tag].update({int(e.step): float(e.value) for e in acc.Scalars(tag)})
    for tag, points in found.items():
        if not points:
            raise SystemExit(f"{run_dir / 'tensorboard'}: no {tag} scalars (a run made before RunClock?)")
    return found


def run_figure(run_dir: Path, factor: float) -> dict[str, Any]:
    """One run's curve and the first validation that reaches ``factor x baseline``."""
    metrics_path = run_dir / "metrics.json"
    try:
        metrics = json.loads(metrics_path.read_text())
        baseline = float(metrics["baseline"]["abs_rel"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(
            f"{metrics_path}: expected a finished run's metrics with baseline.abs_rel ({err})"
        ) from None
    found = scalars(run_dir)
    target = factor * baseline
    # One point of each tag per validation, paired in order. RunClock logs beside the val/ metrics; the
    # version of commit 8afc82f logged at the trainer's global step, one after Lightning's step for the
    # validation's metrics, so a pair may differ by one step, never more.
    vals, clocks = sorted(found["val/abs_rel"].items()), sorted(found["time/cpu_seconds"].items())
    spent = sorted(found["time/validation_cpu_seconds"].items())
    if not len(vals) == len(clocks) == len(spent):
        raise SystemExit(f"{run_dir}: {len(vals)} validations but {len(clocks)} time/cpu_seconds points")
    curve = []
    for (step, abs_rel), (clock_step, cpu), (_, validation_cpu) in zip(vals, clocks, spent, strict=True):
        if clock_step - step not in (0, 1):
            raise SystemExit(f"{run_dir}: val/abs_rel at step {step} pairs with time/* at step {clock_step}")
        curve.append({"step": step, "val_abs_rel": abs_rel, "train_cpu_seconds": cpu - validation_cpu})
    first = next((point for point in curve if point["val_abs_rel"] <= target), None)
    return {
        "run_dir": str(run_dir),
        "seed": metrics.get("seed"),
        "baseline_abs_rel": baseline,
        "target_abs_rel": target,
        "reached_at": first,
        "train_cpu_seconds": first["train_cpu_seconds"] if first else None,
        "curve": curve,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dirs", type=Path, nargs="+")
    parser.add_argument("--commit", required=True, help="the commit the runs were made with")
    parser.add_argument("--factor", type=float, default=0.5, help="target: factor x the baseline abs rel")
    parser.add_argument("--out", type=Path, default=bc.DEFAULT_RESULTS)
    args = parser.parse_args(argv)

    runs = [run_figure(run_dir, args.factor) for run_dir in args.run_dirs]
    for run in runs:
        reached = run["reached_at"]
        where = (
            f"step {reached['step']} (val abs rel {reached['val_abs_rel']:.4f}), "
            f"{reached['train_cpu_seconds']:.0f} training CPU-s"
            if reached
            else "never"
        )
        print(f"{run['run_dir']}: seed {run['seed']}, target {run['target_abs_rel']:.4f}: {where}")
    seconds = [math.inf if r["train_cpu_seconds"] is None else r["train_cpu_seconds"] for r in runs]
    median = statistics.median(seconds)
    value = None if math.isinf(median) else median
    print(f"time_to_quality: {value} CPU-s (median of {len(runs)} runs)")
    results = bc.read_json(args.out)
    results["time_to_quality"] = value
    results["time_to_quality_detail"] = {
        "definition": f"training CPU-seconds to the first validation with abs rel <= {args.factor:g} x the "
        "train-set-mean baseline (test split), median over the runs",
        "commit": args.commit,
        "command": bc.command_line(),
        "runs": runs,
    }
    bc.write_results(args.out, results)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
