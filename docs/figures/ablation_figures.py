"""Draw the paper's Figure 5 from an ablation sweep's own event files.

    python docs/figures/ablation_figures.py SWEEP_DIR OUT_DIR [--models d,d_dis] [--tag train/recon_bis]

SWEEP_DIR holds the sweep's runs (``python train.py -m hparams_search=ablation``: one folder per job, each
with ``metrics.json`` and ``tensorboard/``). Writes ``OUT_DIR/fig5_recon_bis.png``: for each model, the
mean over its seeds of ``--tag`` (the bilinear sampler's finest-scale appearance loss) against the
optimizer step, with thin lines at mean ± one standard deviation; the paper's Figure 5 compares the BIS
reconstruction loss of models trained with BIS only (``d``) and with BIS + DISNet (``d_dis``). Prints the
final mean ± std of each model. (Figure 4, DISNet's reconstructions beside BIS's on the same frames, is
``make_figures.py RUN_DIR`` on a ``d_dis`` run.)
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from make_figures import Series, plot_png
from seed_curves import val_curve

COLOURS = {"d": (31, 119, 180), "d_dis": (214, 39, 40), "d_dis_p": (44, 160, 44)}
LABELS = {"d": "Ours D (BIS only)", "d_dis": "Ours D+DIS", "d_dis_p": "UnDEMoN 2.0"}


def runs_by_model(sweep: Path) -> dict[str, list[Path]]:
    """Run folders (those with ``metrics.json`` and ``tensorboard/``) by ``metrics.json["model"]``."""
    found: dict[str, list[Path]] = {}
    for metrics in sorted(sweep.rglob("metrics.json")):
        model = json.loads(metrics.read_text()).get("model")
        if model is None:
            raise SystemExit(f"{metrics}: no 'model' entry")
        if not (metrics.parent / "tensorboard").is_dir():
            raise SystemExit(
                f"{metrics.parent}: no tensorboard/ folder (was the run logged with logger=csv?)"
            )
        found.setdefault(str(model), []).append(metrics.parent)
    if not found:
        raise SystemExit(f"no metrics.json below {sweep}")
    return found


def mean_band(curves: list[dict[int, float]]) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """Mean and standard deviation over the runs at the steps every run logged."""
    steps = sorted(set.intersection(*(set(c) for c in curves)))
    mean = [(s, statistics.fmean(c[s] for c in curves)) for s in steps]
    std = [(s, statistics.stdev(c[s] for c in curves) if len(curves) > 1 else 0.0) for s in steps]
    return mean, std


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--models", default="d,d_dis", help="models to draw, comma-separated")
    parser.add_argument("--tag", default="train/recon_bis")
    args = parser.parse_args(argv)
    runs = runs_by_model(args.sweep_dir)
    series: list[Series] = []
    for model in args.models.split(","):
        if model not in runs:
            raise SystemExit(f"{args.sweep_dir}: no run of model {model} (found {sorted(runs)})")
        mean, std = mean_band([dict(val_curve(run, args.tag)) for run in runs[model]])
        colour = COLOURS.get(model, (0, 0, 0))
        faint = tuple(int(c + (255 - c) * 0.6) for c in colour)
        label = f"{LABELS.get(model, model)}, {len(runs[model])} seeds"
        series.append((label, colour, mean, "line"))
        series.append(
            ("  mean ± std", faint, [(s, m + d) for (s, m), (_, d) in zip(mean, std, strict=True)], "line")
        )
        series.append(("", faint, [(s, m - d) for (s, m), (_, d) in zip(mean, std, strict=True)], "line"))
        step, value = mean[-1]
        print(f"{model}: {args.tag} at step {step}: {value:.4f} ± {std[-1][1]:.4f} ({len(runs[model])} runs)")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    out = args.out_dir / f"fig5_{args.tag.split('/')[-1]}.png"
    plot_png(series, out, f"{args.tag}: mean over seeds (thin: ± std)")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
