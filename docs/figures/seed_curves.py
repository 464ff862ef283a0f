"""Draw the validation abs rel of several training runs against the step, to one figure.

    python docs/figures/seed_curves.py OUT.png RUN_DIR [RUN_DIR ...]

Each RUN_DIR is a ``train.py`` run directory; its ``val/abs_rel`` points are read from ``tensorboard/``
and its seed, test abs rel (a ring at the last step) and train-set-mean baseline on the test split from
``metrics.json``. A grey line marks half that baseline (the first run's), the target of issue #22. Prints
each run's points.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from make_figures import Series, plot_png

COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (140, 86, 75)]


def val_curve(run_dir: Path, tag: str = "val/abs_rel") -> list[tuple[int, float]]:
    """``tag``'s (step, value) points in the run's event files (a step logged twice keeps its last)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[int, float] = {}
    for path in sorted((run_dir / "tensorboard").glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            points.update({int(e.step): float(e.value) for e in acc.Scalars(tag)})
    if not points:
        raise SystemExit(f"no {tag} scalars in {run_dir / 'tensorboard'}")
    return sorted(points.items())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("run_dirs", type=Path, nargs="+")
    args = parser.parse_args(argv)

    series: list[Series] = []
    baseline, last = None, 0
    for i, run_dir in enumerate(args.run_dirs):
        metrics = json.loads((run_dir / "metrics.json").read_text())
        baseline = baseline or metrics["baseline"]["abs_rel"]
        curve, colour, label = val_curve(run_dir), COLOURS[i % len(COLOURS)], f"seed {metrics['seed']}"
        last = max(last, curve[-1][0])
        series.append((f"{label} val", colour, curve, "line"))
        series.append((f"{label} test", colour, [(curve[-1][0], metrics["test"]["abs_rel"])], "dot"))
        points = ", ".join(f"step {s}: {v:.4f}" for s, v in curve)
        print(f"{run_dir}: {label}, val {points}; test {metrics['test']['abs_rel']:.4f}")
    half = [(0, 0.5 * baseline), (last, 0.5 * baseline)]
    series.append(("0.5 x mean (test)", (150, 150, 150), half, "line"))
    plot_png(series, args.out, "abs rel: validation (lines), test (rings), half the train-set mean (grey)")
    print(f"{args.out}: {len(args.run_dirs)} runs")


if __name__ == "__main__":
    main()
