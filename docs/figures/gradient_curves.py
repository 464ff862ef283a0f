"""Draw the gradient probe of runs trained with ``'callbacks=[default,disparity_gradients]'``.

    python docs/figures/gradient_curves.py OUT.png RUN_DIR[=LABEL] ...

For each run, ``grad/cos_L1ap_L2ap`` (the cosine of L1ap's and L2ap's gradients on DispNet's finest
disparity) and the ratio ``grad/L2ap_rms / grad/L1ap_rms`` against the optimizer step, one colour per
run; prints each curve's mean over the run.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

from make_figures import Series, plot_png
from seed_curves import val_curve

PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14)]


def main(argv: list[str]) -> None:
    if len(argv) < 2:
        raise SystemExit(__doc__)
    out, runs = Path(argv[0]), argv[1:]
    series: list[Series] = []
    for colour, spec in zip(PALETTE, runs, strict=False):
        path, _, label = spec.partition("=")
        run = Path(path)
        label = label or run.name
        cos = dict(val_curve(run, "grad/cos_L1ap_L2ap"))
        l1, l2 = dict(val_curve(run, "grad/L1ap_rms")), dict(val_curve(run, "grad/L2ap_rms"))
        ratio = {s: l2[s] / l1[s] for s in sorted(set(l1) & set(l2)) if l1[s] > 0}
        series.append((f"{label}: cosine", colour, sorted(cos.items()), "line"))
        series.append((f"{label}: rms L2ap / L1ap", colour, sorted(ratio.items()), "dot"))
        print(
            f"{label}: mean cosine {statistics.fmean(cos.values()):+.3f}, "
            f"mean rms ratio L2ap/L1ap {statistics.fmean(ratio.values()):.3g} ({len(cos)} points)"
        )
    plot_png(series, out, "L1ap vs L2ap gradient on DispNet's finest disparity", size=(860, 420))
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
