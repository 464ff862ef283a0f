"""Metric names, their labels and every table the project prints or writes (markdown, CSV, rich).

One home for how results look: training's console table and ``metrics_table.{csv,md}``
(:class:`~undemon.callbacks.MetricTable`), ``eval.py``'s ``metrics.md`` (our rows under the paper's) and
per-image CSV, and ``undemon-table``. Only the standard library is imported at module level, so the CLI
starts fast; ``rich`` is imported where a rich table is built.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Final, Protocol

#: The seven depth errors of the Eigen-split protocol, in the paper's column order.
DEPTH_METRIC_NAMES: Final[tuple[str, ...]] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
#: KITTI 2015 stereo: the depth errors with D1-all (%) before the accuracies (the paper's Table 2).
STEREO_METRIC_NAMES: Final[tuple[str, ...]] = (*DEPTH_METRIC_NAMES[:4], "d1_all", *DEPTH_METRIC_NAMES[4:])
#: Disparity errors in pixels at GT resolution (a stereo folder with ``disp/``): end-point error, the
#: percentages of pixels off by more than 1, 2, 3 px (Middlebury's bad-k) and KITTI's D1 (%).
DISPARITY_METRIC_NAMES: Final[tuple[str, ...]] = ("epe", "bad1", "bad2", "bad3", "d1_all")
#: Snippet pose errors: ATE after per-snippet scale alignment, metric ATE (m), rotation error (rad).
POSE_METRIC_NAMES: Final[tuple[str, ...]] = ("ate_aligned", "ate_metric", "re")
#: Whole-sequence odometry errors (:func:`undemon.eval.pose.sequence_metrics`): ATE after Sim(3) and SE(3)
#: Umeyama alignment (m), RPE between consecutive frames, KITTI's t_rel / r_rel over 100-800 m segments
#: (as predicted, and after the Sim(3) scale), the Sim(3) scale, the GT path length and segment count.
SEQUENCE_METRIC_NAMES: Final[tuple[str, ...]] = (
    "ate",
    "ate_se3",
    "rpe_trans",
    "rpe_rot",
    "t_rel",
    "r_rel",
    "t_rel_scaled",
    "scale",
    "length",
    "segments",
)

METRIC_LABELS: Final[dict[str, str]] = {
    "abs_rel": "Abs Rel",
    "sq_rel": "Sq Rel",
    "rmse": "RMSE",
    "rmse_log": "RMSE log",
    "d1_all": "D1-all",
    "epe": "EPE (px)",
    "bad1": "bad-1px (%)",
    "bad2": "bad-2px (%)",
    "bad3": "bad-3px (%)",
    "a1": "δ<1.25",
    "a2": "δ<1.25²",
    "a3": "δ<1.25³",
    "ate_aligned": "ATE (scale-aligned)",
    "ate_metric": "ATE (m)",
    "re": "RE (rad)",
    "ate": "ATE Sim(3) (m)",
    "ate_se3": "ATE SE(3) (m)",
    "rpe_trans": "RPE trans (m)",
    "rpe_rot": "RPE rot (deg)",
    "t_rel": "t_rel (%)",
    "r_rel": "r_rel (deg/100 m)",
    "t_rel_scaled": "t_rel Sim(3) scale (%)",
    "scale": "Sim(3) scale",
    "length": "length (m)",
    "segments": "segments",
}
#: Accuracy metrics; the others are errors (lower is better).
HIGHER_IS_BETTER: Final[frozenset[str]] = frozenset({"a1", "a2", "a3"})


def label(name: str) -> str:
    """The column label of a metric (its name when it has none, e.g. ``09/t_ate``)."""
    return METRIC_LABELS.get(name, name)


def format_value(value: object, digits: int = 4) -> str:
    """A table cell: numbers with ``digits`` decimals, ``-`` for None / NaN, anything else as text."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float)):
        return f"{float(value):.{digits}f}"
    return str(value)


def format_significant(value: object, digits: int = 3) -> str:
    """A table cell for measurements of any magnitude: numbers to ``digits`` significant figures (no
    exponent; integers as they are), ``-`` for None / NaN / infinity, anything else as text."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "-" if value is None else str(value)
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        return "-"
    if value == 0:
        return "0"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    return f"{value:.{decimals}f}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """GitHub-flavoured markdown table with columns padded to equal width (readable as plain text too).

    Cells are used as given (``str()``); returns the lines joined by ``\\n`` with a trailing newline.
    """
    body = [[str(c) for c in row] for row in rows]
    widths = [max(len(str(c)) for c in column) for column in zip(header, *body, strict=True)]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, body)]) + "\n"


def csv_text(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """CSV text (``\\n`` line ends) with a header line; cells written as ``csv`` writes them."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(list(header))
    writer.writerows(rows)
    return out.getvalue()


def dict_rows(rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> list[list[Any]]:
    """The values of ``columns`` of each mapping (empty where a key is missing), for the table writers."""
    return [[row.get(c, "") for c in columns] for row in rows]


class Published(Protocol):
    """A published result row (:class:`undemon.eval.published.PublishedRow`)."""

    method: str
    supervision: str
    values: Mapping[str, float | None]
    note: str
    source: str


def comparison_table(
    our_rows: Sequence[Mapping[str, object]],
    published: Sequence[Published] = (),
    columns: Sequence[str] | None = None,
) -> str:
    """Markdown table with the published rows first and ours below them (``eval.py``'s ``metrics.md``).

    Args:
        our_rows: dicts with ``method`` (and optionally ``supervision``, ``source``) plus metric values.
        published: rows to show above ours (:func:`undemon.eval.published.published_rows`); may be empty.
        columns: metric keys in order; default: the published rows' keys, then any further keys of ours.

    Missing values show as ``-``; every row says where it comes from ("published" or "this run").
    """
    if columns is None:
        keys: list[str] = []
        for values in [row.values for row in published] + [dict(row) for row in our_rows]:
            keys += [k for k in values if k not in keys and k not in ("method", "supervision", "source")]
        columns = keys
    header = ["Method", "Supervision", "Source", *(label(c) for c in columns)]
    rows = [
        [
            f"{row.method} ({row.note})" if row.note else row.method,
            row.supervision,
            row.source,
            *(format_value(row.values.get(c)) for c in columns),
        ]
        for row in published
    ]
    rows += [
        [
            str(ours.get("method", "ours")),
            str(ours.get("supervision", "-")),
            str(ours.get("source", "this run")),
            *(format_value(ours.get(c)) for c in columns),
        ]
        for ours in our_rows
    ]
    return markdown_table(header, rows)


def rich_table(title: str, rows: Mapping[str, Mapping[str, float]], names: Sequence[str]) -> Any:
    """A ``rich`` table of metrics, one row per entry of ``rows`` (label -> values), columns ``names``."""
    from rich.table import Table

    table = Table(title=title)
    table.add_column("", no_wrap=True)
    for name in names:
        table.add_column(label(name), justify="right")
    for row_label, values in rows.items():
        table.add_row(row_label, *(format_value(values[n]) if n in values else "-" for n in names))
    return table


def config_tree(cfg: Any, first: Sequence[str] = ()) -> Any:
    """A ``rich`` tree of a composed config (lightning-hydra-template's ``print_config_tree``): one branch per
    top-level key (``first`` in that order, then the rest; ``hydra`` left out), each holding its YAML,
    interpolations resolved where they can be (an unresolvable one is shown as written)."""
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException
    from rich.syntax import Syntax
    from rich.tree import Tree

    tree = Tree("config", style="dim", guide_style="dim")
    keys = [k for k in first if k in cfg] + [k for k in cfg if k not in first and k != "hydra"]
    for key in keys:
        branch = tree.add(str(key), style="bold", guide_style="dim")
        node = OmegaConf.select(cfg, str(key), throw_on_resolution_failure=False)
        if isinstance(node, DictConfig):
            try:
                text = OmegaConf.to_yaml(node, resolve=True)
            except OmegaConfBaseException:
                text = OmegaConf.to_yaml(node)
        else:
            text = str(node)
        branch.add(Syntax(text.rstrip() or "{}", "yaml", theme="ansi_dark", background_color="default"))
    return tree
