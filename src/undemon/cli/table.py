"""``undemon-table``: collect an ablation sweep's ``metrics.json`` files into the paper's Table 1.

Usage::

    undemon-table SWEEP_DIR [--out DIR] [--format md|csv|both]

Every ``metrics.json`` below ``SWEEP_DIR`` (searched recursively, so a Hydra multirun folder with
``0/``, ``1/``, … job folders works, as does a folder of separate runs) is one run. Runs are grouped by
model variant: ``metrics.json["model"]``, or when that key is absent the choice Hydra recorded in the
run's ``.hydra/`` folder. Rows follow the paper's Table 1: "Train set mean" (the ``baseline`` entry),
"Ours D" (``d``), "Ours D+DIS" (``d_dis``) and "UnDEMoN 2.0" (``d_dis_p``); variants without runs are
left out. Each cell is ``mean ± std`` of the ``test`` metrics over that variant's runs (seeds), with
the sample standard deviation (ddof = 1).

One-seed rule: the spread of a single run is unknown, not zero, so such a cell reads ``mean ± n/a`` in
markdown and has an empty ``*_std`` field in the CSV.

Paired differences: two rows' mean ± std overlap even when one model beats the other on every seed, so
under Table 1 a second table compares each model row with the first model row F (normally "Ours D") seed
by seed. Over the seeds both rows have, each metric's differences ``M - F`` give a mean and its two-sided
95 % Student-t interval ``mean ± t_{0.975, n-1} · sd / sqrt(n)`` (sd with ddof = 1; the quantile is
computed by :func:`t_quantile`). A cell reads ``-0.0123 [-0.0201, -0.0045]``, bold where the interval
excludes 0 (a real difference at the 5 % level; negative is better for errors, positive for δ). The
"Seeds paired" column counts the common seeds and names those only one row has, which are left out.
One common seed gives ``mean [n/a]`` (unknown spread, never a zero-width interval), none gives ``n/a``.

Outputs: the markdown (Table 1, then the paired table with its caption and legend) goes to stdout and to
``ablation_table.md``; the CSV of Table 1 to ``ablation_table.csv``, and the paired table to its own
``ablation_paired.csv`` (so each file is one CSV with one header): columns ``method, model,
reference_model, n_paired, seeds, unpaired_seeds`` and ``<metric>_diff`` / ``_low`` / ``_high``, empty
where unknown. With ``--format csv`` stdout is Table 1's CSV alone. Files go in ``SWEEP_DIR`` (or
``--out``); the paired CSV is written only when there are two model rows to compare.

A malformed or incomplete ``metrics.json``, two runs with the same model and seed, or a folder without
runs is an error that names the file; nothing is skipped silently: a Hydra job folder without
``metrics.json`` (a failed or unfinished job) is named in a warning on stderr.

Metric names, labels and the markdown/CSV writers are :mod:`undemon.report`'s; this module needs only the
standard library and omegaconf, so the CLI starts fast.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from omegaconf import ListConfig, OmegaConf

from undemon.errors import DataError, UndemonError
from undemon.io import atomic_write_text
from undemon.report import DEPTH_METRIC_NAMES, HIGHER_IS_BETTER, csv_text, label, markdown_table

MODELS: Final[tuple[tuple[str, str], ...]] = (
    ("d", "Ours D"),
    ("d_dis", "Ours D+DIS"),
    ("d_dis_p", "UnDEMoN 2.0"),
)
"""``(model variant, row label)`` in the paper's row order."""

BASELINE_LABEL: Final[str] = "Train set mean"
OUTPUT_STEM: Final[str] = "ablation_table"
PAIRED_CSV: Final[str] = "ablation_paired.csv"


# ----------------------------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class Run:
    """One training run of the sweep, read from its ``metrics.json``."""

    path: Path
    model: str
    seed: int
    test: dict[str, float]
    baseline: dict[str, float]


def _metric_block(path: Path, data: Mapping[str, Any], section: str) -> dict[str, float]:
    block = data.get(section)
    if not isinstance(block, Mapping):
        raise DataError(
            path, f"expected an object under '{section}' with keys {', '.join(DEPTH_METRIC_NAMES)}"
        )
    values: dict[str, float] = {}
    for key in DEPTH_METRIC_NAMES:
        value = block.get(key)
        # bool is an int subclass; "true" is never a metric value.
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise DataError(path, f"'{section}.{key}' must be a finite number, got {value!r}")
        values[key] = float(value)
    return values


def _hydra_record(run_dir: Path, key: str) -> str | None:
    """The value Hydra recorded for ``key`` (``model`` or ``seed``) in ``run_dir/.hydra``, or ``None``.

    Looked up, in order: ``hydra.yaml`` ``hydra.runtime.choices`` (the config-group choice even when an
    experiment file picked it), the command-line ``overrides.yaml`` (``key=v``, ``+key=v``, ``++key=v``),
    and ``config.yaml`` (``seed``, or ``model.name`` for the model).
    """
    hydra_dir = run_dir / ".hydra"
    sources = (
        ("hydra.yaml", f"hydra.runtime.choices.{key}"),
        ("overrides.yaml", None),
        ("config.yaml", "model.name" if key == "model" else key),
    )
    for name, select in sources:
        file = hydra_dir / name
        if not file.is_file():
            continue
        try:
            loaded = OmegaConf.load(file)
        except Exception as exc:  # omegaconf raises several yaml/parser types
            raise DataError(file, f"cannot parse YAML: {exc}") from exc
        if isinstance(loaded, ListConfig):  # overrides.yaml: a list of "key=value" strings
            for override in loaded:
                lhs, sep, rhs = str(override).partition("=")
                if sep and lhs.lstrip("+") == key:
                    return rhs
        elif select is not None:
            value = OmegaConf.select(loaded, select, default=None, throw_on_missing=False)
            if isinstance(value, str | int) and not isinstance(value, bool):
                return str(value)
    return None


def load_run(path: Path) -> Run:
    """Read and validate one run's ``metrics.json`` (model and seed may come from ``.hydra/``)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(path, f"not a readable JSON file: {exc}") from exc
    if not isinstance(data, dict):
        raise DataError(path, f"expected a JSON object, got {type(data).__name__}")

    # .hydra/ is read only when metrics.json lacks the key, so its absence never matters otherwise.
    model = data["model"] if "model" in data else _hydra_record(path.parent, "model")
    known = [m for m, _ in MODELS]
    if model not in known:
        raise DataError(
            path,
            f"model variant {model!r} is not one of {', '.join(known)} "
            "(taken from 'model', else from .hydra/hydra.yaml, overrides.yaml or config.yaml)",
        )
    seed: Any = data["seed"] if "seed" in data else _hydra_record(path.parent, "seed")
    # int("1") for a value read from YAML; bools and floats are not seeds.
    if isinstance(seed, str) and seed.lstrip("-").isdigit():
        seed = int(seed)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise DataError(path, f"'seed' must be an integer (in metrics.json or .hydra/), got {seed!r}")
    return Run(path, model, seed, _metric_block(path, data, "test"), _metric_block(path, data, "baseline"))


def find_runs(sweep_dir: Path) -> list[Run]:
    """Every run under ``sweep_dir`` (recursive search for ``metrics.json``), sorted by path.

    Raises:
        DataError: no folder, no runs, an invalid file, or two runs of the same model and seed (their
            average would weigh that seed twice).
    """
    if not sweep_dir.is_dir():
        raise DataError(sweep_dir, "not a directory")
    paths = sorted(sweep_dir.rglob("metrics.json"))
    if not paths:
        raise DataError(sweep_dir, "no metrics.json found below this folder (each finished run writes one)")
    runs: list[Run] = []
    seen: dict[tuple[str, int], Path] = {}
    for path in paths:
        run = load_run(path)
        other = seen.setdefault((run.model, run.seed), path)
        if other != path:
            raise DataError(path, f"same model '{run.model}' and seed {run.seed} as {other}")
        runs.append(run)
    return runs


def find_unfinished(sweep_dir: Path) -> list[Path]:
    """Hydra job folders (they hold ``.hydra/config.yaml``) below ``sweep_dir`` without a
    ``metrics.json``: jobs that failed or are still running. They cannot be in the table; the CLI
    names them on stderr so a missing seed is never a surprise."""
    jobs = sorted(p.parent.parent for p in sweep_dir.rglob(".hydra/config.yaml"))
    return [job for job in jobs if not (job / "metrics.json").is_file()]


# ----------------------------------------------------------------------------------------- Student t

_CF_EPS: Final[float] = 1e-15
_CF_MAX_TERMS: Final[int] = 10_000
_CF_TINY: Final[float] = 1e-300
_T_MAX: Final[float] = 1e150
"""Where :func:`t_quantile`'s bracket stops growing: ``t * t`` must stay finite. Only ``p`` within about
1e-150 of 0 or 1 (for one degree of freedom) lies beyond, far past any confidence level."""


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function, by the modified Lentz method.

    Converges fast for ``x < (a + 1) / (a + b + 2)``; :func:`_betainc_pair` swaps ``a`` and ``b``
    otherwise.
    """
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > _CF_TINY else _CF_TINY)
    fraction = d
    for m in range(1, _CF_MAX_TERMS):
        # Two terms per step: the even coefficient m(b-m)x / ..., then the odd -(a+m)(a+b+m)x / ...
        for coefficient in (
            m * (b - m) * x / ((a + 2 * m - 1.0) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1.0)),
        ):
            d = 1.0 + coefficient * d
            d = 1.0 / (d if abs(d) > _CF_TINY else _CF_TINY)
            c = 1.0 + coefficient / c
            c = c if abs(c) > _CF_TINY else _CF_TINY
            fraction *= c * d
        if abs(c * d - 1.0) < _CF_EPS:
            return fraction
    raise ArithmeticError(f"incomplete beta continued fraction did not converge (a={a}, b={b}, x={x})")


def _betainc_pair(a: float, b: float, x: float, y: float) -> tuple[float, float]:
    """``(I_x(a, b), I_y(b, a))`` with ``y = 1 - x`` as the caller computed it: the regularized incomplete
    beta function and its complement, for ``a, b > 0``, ``0 < x < 1``.

    The one on the side where the continued fraction converges is computed, the other is 1 minus it, so
    the smaller of the two keeps its relative precision (``1.0 - x`` here would lose a small ``y``'s).
    """
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log(y)
    if x < (a + 1.0) / (a + b + 2.0):
        value = math.exp(log_front) * _beta_fraction(a, b, x) / a
        return value, 1.0 - value
    complement = math.exp(log_front) * _beta_fraction(b, a, y) / b
    return 1.0 - complement, complement


def _t_halves(t: float, df: float) -> tuple[float, float]:
    """``(P(0 < T < t), P(T > t))`` of Student's t with ``df`` degrees of freedom, for ``t > 0``; they sum
    to 1/2 and each is computed, not found as 1/2 minus the other."""
    x, y = df / (df + t * t), t * t / (df + t * t)
    tail, central = _betainc_pair(df / 2.0, 0.5, x, y)
    return 0.5 * central, 0.5 * tail


def t_quantile(p: float, df: float) -> float:
    """Student-t inverse CDF: the ``t`` with ``P(T <= t) = p``, for ``0 < p < 1`` and ``df > 0``.

    Bisection down to adjacent floats on the incomplete beta function (Lentz's continued fraction), so
    any ``df`` works, not a table's. Relative error (against 60-digit mpmath): below 1e-12 for ``df`` up
    to 1000, 1e-10 at 1e5, 1e-7 at 1e8, where the ``lgamma`` differences lose digits.
    """
    if not 0.0 < p < 1.0 or not df > 0.0:
        raise ValueError(f"t_quantile needs 0 < p < 1 and df > 0, got p={p}, df={df}")
    if p == 0.5:
        return 0.0
    # Match whichever of P(0 < T < |t|) and P(T > |t|) is smaller: its target is exact (p - 0.5 and 1 - p
    # have no rounding error where they are used) and so is its computed value.
    central, tail = abs(p - 0.5), min(p, 1.0 - p)
    use_tail = tail < central
    low, high = 0.0, 1.0

    def below(t: float) -> bool:
        """Whether ``t`` lies below ``|quantile|``."""
        t_central, t_tail = _t_halves(t, df)
        return t_tail > tail if use_tail else t_central < central

    while below(high):
        if high >= _T_MAX:
            raise ValueError(f"t_quantile: p={p} is too close to 0 or 1 for df={df}")
        low, high = high, 2.0 * high
    while (mid := 0.5 * (low + high)) not in (low, high):
        low, high = (mid, high) if below(mid) else (low, mid)
    return mid if p > 0.5 else -mid


# ------------------------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Row:
    """One table row: per-metric mean and sample std (``None`` with a single run) over ``n_runs`` runs.

    A model row's runs all have distinct seeds (see :func:`find_runs`); the baseline row pools every run.
    """

    label: str
    model: str
    supervision: str
    n_runs: int
    seeds: tuple[int, ...]
    mean: dict[str, float]
    std: dict[str, float | None]


def _row(
    label: str, model: str, supervision: str, runs: Sequence[Run], blocks: Sequence[dict[str, float]]
) -> Row:
    mean = {k: statistics.fmean(b[k] for b in blocks) for k in DEPTH_METRIC_NAMES}
    std = {k: statistics.stdev(b[k] for b in blocks) if len(blocks) > 1 else None for k in DEPTH_METRIC_NAMES}
    return Row(label, model, supervision, len(runs), tuple(sorted({r.seed for r in runs})), mean, std)


def summarise(runs: Sequence[Run]) -> list[Row]:
    """Table rows in the paper's order: the train-set-mean baseline (over all runs, since every run
    evaluates it on the same test split), then one row per model variant that has runs.

    The supervision column follows the paper: the baseline uses ground-truth depth (D), our models are
    trained on stereo pairs / monocular sequences (MS).
    """
    rows = [_row(BASELINE_LABEL, "", "D", runs, [r.baseline for r in runs])]
    for model, row_label in MODELS:
        group = [r for r in runs if r.model == model]
        if group:
            rows.append(_row(row_label, model, "MS", group, [r.test for r in group]))
    return rows


def format_cell(mean: float, std: float | None) -> str:
    """``"0.1234 ± 0.0056"``; ``"0.1234 ± n/a"`` for a single run (see the module docstring)."""
    return f"{mean:.4f} ± {'n/a' if std is None else f'{std:.4f}'}"


def _best(rows: Sequence[Row]) -> dict[str, float]:
    """Best model mean per metric (the paper sets it in bold); the baseline row does not compete."""
    models = [r for r in rows if r.model]
    pick = {k: (max if k in HIGHER_IS_BETTER else min) for k in DEPTH_METRIC_NAMES}
    return {k: pick[k](r.mean[k] for r in models) for k in pick} if len(models) > 1 else {}


def render_markdown(rows: Sequence[Row]) -> str:
    """The paper's Table 1 layout; the best model value of each column is bold."""
    best = _best(rows)
    header = ["Method", "Supervision", "Runs", *(label(k) for k in DEPTH_METRIC_NAMES)]
    body = []
    for row in rows:
        cells = []
        for key in DEPTH_METRIC_NAMES:
            cell = format_cell(row.mean[key], row.std[key])
            cells.append(f"**{cell}**" if row.model and best.get(key) == row.mean[key] else cell)
        body.append([row.label, row.supervision, str(row.n_runs), *cells])
    return markdown_table(header, body)


def _csv_number(value: float | None) -> str:
    """A CSV field: 10 significant digits, empty for an unknown value."""
    return "" if value is None else f"{value:.10g}"


def _csv_seeds(seeds: Sequence[int]) -> str:
    """Seeds as one CSV field, ``0;1;2``."""
    return ";".join(map(str, seeds))


def render_csv(rows: Sequence[Row]) -> str:
    """One line per row: ``<metric>_mean`` / ``<metric>_std`` columns to 10 significant digits (std empty
    for a single run) and the distinct seeds as ``0;1;2``."""
    header = [
        "method",
        "model",
        "supervision",
        "n_runs",
        "seeds",
        *(f"{k}_{s}" for k in DEPTH_METRIC_NAMES for s in ("mean", "std")),
    ]
    body = [
        [
            row.label,
            row.model,
            row.supervision,
            row.n_runs,
            _csv_seeds(row.seeds),
            *(_csv_number(v) for k in DEPTH_METRIC_NAMES for v in (row.mean[k], row.std[k])),
        ]
        for row in rows
    ]
    return csv_text(header, body)


# ---------------------------------------------------------------------------- paired differences


@dataclass(frozen=True)
class Interval:
    """A mean and its two-sided 95 % Student-t interval; ``low``/``high`` are ``None`` with one value."""

    mean: float
    low: float | None
    high: float | None

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies wholly above or below 0: the difference is real at the 5 % level."""
        return self.low is not None and self.high is not None and (self.low > 0.0 or self.high < 0.0)


def t_interval(values: Sequence[float]) -> Interval:
    """``mean ± t_{0.975, n-1} · sd / sqrt(n)`` of ``values`` (``sd`` with ddof = 1); one value has an
    unknown spread, so its bounds are ``None``, never a zero-width interval."""
    mean = statistics.fmean(values)
    if len(values) < 2:
        return Interval(mean, None, None)
    half = t_quantile(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return Interval(mean, mean - half, mean + half)


@dataclass(frozen=True)
class PairedRow:
    """A model row minus the reference (first) model row, seed by seed, over the seeds both have.

    ``diff`` is empty when the two rows share no seed; ``unpaired`` are the seeds only one row has.
    """

    label: str
    model: str
    reference_label: str
    reference_model: str
    seeds: tuple[int, ...]
    unpaired: tuple[int, ...]
    diff: dict[str, Interval]


def paired_differences(runs: Sequence[Run]) -> list[PairedRow]:
    """Per model row after the first (in the paper's order, among the models with runs): the per-seed
    differences ``model - first`` of each ``test`` metric over their common seeds, as a :func:`t_interval`.

    Pairing by seed cancels the part of the seed-to-seed variation both models share (a seed fixes, for
    example, the batch order of both), which comparing the two rows' mean ± std would leave in.
    """
    by_model = {m: {r.seed: r.test for r in runs if r.model == m} for m, _ in MODELS}
    present = [(m, row_label) for m, row_label in MODELS if by_model[m]]
    if len(present) < 2:
        return []
    (ref_model, ref_label), *others = present
    reference = by_model[ref_model]
    rows = []
    for model, row_label in others:
        tests = by_model[model]
        common = sorted(tests.keys() & reference.keys())
        diff = (
            {k: t_interval([tests[s][k] - reference[s][k] for s in common]) for k in DEPTH_METRIC_NAMES}
            if common
            else {}
        )
        unpaired = tuple(sorted(tests.keys() ^ reference.keys()))
        rows.append(PairedRow(row_label, model, ref_label, ref_model, tuple(common), unpaired, diff))
    return rows


def format_interval(interval: Interval | None) -> str:
    """``"-0.0123 [-0.0201, -0.0045]"``, bold when the interval excludes 0; ``"-0.0123 [n/a]"`` for one
    paired seed, ``"n/a"`` for none."""
    if interval is None:
        return "n/a"
    if interval.low is None or interval.high is None:
        return f"{interval.mean:.4f} [n/a]"
    cell = f"{interval.mean:.4f} [{interval.low:.4f}, {interval.high:.4f}]"
    return f"**{cell}**" if interval.excludes_zero else cell


def render_paired_markdown(paired: Sequence[PairedRow]) -> str:
    """The caption, the paired-difference table and its legend; ``""`` without a model to compare."""
    if not paired:
        return ""
    reference = paired[0].reference_label
    header = ["Method", "Seeds paired", *(label(k) for k in DEPTH_METRIC_NAMES)]
    body = []
    for row in paired:
        seeds = f"{len(row.seeds)}" + (
            f" (unpaired: {', '.join(map(str, row.unpaired))})" if row.unpaired else ""
        )
        body.append([row.label, seeds, *(format_interval(row.diff.get(k)) for k in DEPTH_METRIC_NAMES)])
    legend = (
        f"Each cell: mean of the per-seed differences (row - {reference}) [95 % t-interval]; bold: the "
        "interval excludes 0. Errors: lower is better, so negative favours the row; δ metrics: higher is "
        "better. n/a: fewer than two paired seeds (no interval) or none (no difference)."
    )
    title = f"Paired difference to {reference} (same seeds, 95 % t-interval)"
    return f"{title}\n\n{markdown_table(header, body)}\n{legend}\n"


def _interval_fields(interval: Interval | None) -> tuple[float | None, float | None, float | None]:
    """``(mean, low, high)``; all ``None`` without a paired seed."""
    return (None, None, None) if interval is None else (interval.mean, interval.low, interval.high)


def render_paired_csv(paired: Sequence[PairedRow]) -> str:
    """One line per compared model: the paired and unpaired seeds as ``0;1;2``, then ``<metric>_diff``,
    ``<metric>_low`` and ``<metric>_high`` to 10 significant digits (empty where unknown)."""
    header = [
        "method",
        "model",
        "reference_model",
        "n_paired",
        "seeds",
        "unpaired_seeds",
        *(f"{k}_{s}" for k in DEPTH_METRIC_NAMES for s in ("diff", "low", "high")),
    ]

    body = [
        [
            row.label,
            row.model,
            row.reference_model,
            len(row.seeds),
            _csv_seeds(row.seeds),
            _csv_seeds(row.unpaired),
            *(_csv_number(v) for k in DEPTH_METRIC_NAMES for v in _interval_fields(row.diff.get(k))),
        ]
        for row in paired
    ]
    return csv_text(header, body)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``undemon-table``; returns the exit status (0 ok, 2 bad input)."""
    parser = argparse.ArgumentParser(
        prog="undemon-table",
        description="Collect every run's metrics.json below SWEEP_DIR into the paper's Table 1 "
        "(mean ± std over seeds), then each model's paired difference to the first model row over the "
        "same seeds with its 95 % t-interval.",
        epilog="With a single seed the spread is unknown: cells read 'mean ± n/a' (empty *_std in the CSV).",
    )
    parser.add_argument(
        "sweep_dir", metavar="SWEEP_DIR", type=Path, help="multirun folder (searched recursively)"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="folder for ablation_table.md/.csv (default: SWEEP_DIR)"
    )
    parser.add_argument(
        "--format", choices=("md", "csv", "both"), default="both", help="which file(s) to write"
    )
    args = parser.parse_args(argv)

    try:
        runs = find_runs(args.sweep_dir)
    except UndemonError as exc:
        print(f"undemon-table: error: {exc}", file=sys.stderr)
        return 2
    for job in find_unfinished(args.sweep_dir):
        print(
            f"undemon-table: warning: {job}: no metrics.json (failed or unfinished run), not in the table",
            file=sys.stderr,
        )
    out_dir: Path = args.out if args.out is not None else args.sweep_dir
    rows, paired = summarise(runs), paired_differences(runs)
    paired_md = render_paired_markdown(paired)
    # Per format, its files in order; stdout gets the first file, so it is a single valid CSV for csv.
    files = {
        "md": {f"{OUTPUT_STEM}.md": render_markdown(rows) + (f"\n{paired_md}" if paired_md else "")},
        "csv": {f"{OUTPUT_STEM}.csv": render_csv(rows)}
        | ({PAIRED_CSV: render_paired_csv(paired)} if paired else {}),
    }
    formats = ("md", "csv") if args.format == "both" else (args.format,)
    print(next(iter(files[formats[0]].values())), end="")
    for fmt in formats:
        for name, text in files[fmt].items():
            atomic_write_text(out_dir / name, text)
            print(f"wrote {out_dir / name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
