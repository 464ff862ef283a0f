"""The paper's published results (UnDEMoN 2.0, Tables 1-3) as data, each table with the protocol
settings its numbers were measured at.

:func:`undemon.report.comparison_table` renders the table that matches an evaluation's settings above
our own rows; an evaluation at other settings (another cap, crop, GT source, baseline or snippet
length) has no published rows, and :func:`published_caption` says so.

Values are copied from the paper's tables. Keys follow our metric names:
``abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3`` (δ < 1.25, 1.25², 1.25³), ``d1_all`` (%), and for Table 3
``<seq>/t_ate``, ``<seq>/r_ate`` per odometry sequence. A ``None`` value is a "-" in the paper.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from undemon.report import DEPTH_METRIC_NAMES, STEREO_METRIC_NAMES


@dataclass(frozen=True)
class PublishedRow:
    """One row of a published table: method, supervision (D depth, M monocular, MS mono+stereo), values."""

    method: str
    supervision: str
    values: Mapping[str, float | None]
    note: str = ""
    source: str = field(default="published")


def _depth(method: str, supervision: str, *values: float | None, note: str = "") -> PublishedRow:
    return PublishedRow(method, supervision, dict(zip(DEPTH_METRIC_NAMES, values, strict=True)), note)


#: Table 1, first part: Eigen split, Garg crop, 80 m cap.
EIGEN_80M: tuple[PublishedRow, ...] = (
    _depth("Train set mean", "D", 0.361, 4.826, 8.102, 0.377, 0.638, 0.804, 0.894),
    _depth("Eigen et al. Fine", "D", 0.203, 1.548, 6.307, 0.282, 0.702, 0.890, 0.958),
    _depth("Liu et al.", "D", 0.201, 1.584, 6.471, 0.273, 0.680, 0.898, 0.967),
    _depth("Garg et al.", "MS", 0.152, 1.226, 5.849, 0.246, 0.784, 0.921, 0.967),
    _depth("SfM Learner", "M", 0.208, 1.768, 6.856, 0.283, 0.678, 0.885, 0.957),
    _depth("Vid2Depth", "M", 0.163, 1.240, 6.220, 0.250, 0.762, 0.916, 0.968, note="δ<1.25³ printed as 968"),
    _depth("Monodepth", "MS", 0.148, 1.344, 5.927, 0.247, 0.803, 0.922, 0.964),
    _depth("UnDeepVO", "MS", 0.183, 1.73, 6.57, 0.283, None, None, None),
    _depth("DeepFeat-VO", "MS", 0.144, 1.391, 5.869, 0.241, 0.803, 0.928, 0.969),
    _depth("UnDEMoN", "MS", 0.139, 1.174, 5.59, 0.239, 0.812, 0.930, 0.968),
    _depth("Ours D", "MS", 0.1365, 1.1391, 5.642, 0.239, 0.813, 0.928, 0.967),
    _depth("Ours D+DIS", "MS", 0.1339, 1.105, 5.448, 0.232, 0.815, 0.930, 0.970),
    _depth("UnDEMoN 2.0", "MS", 0.1277, 1.0125, 5.349, 0.227, 0.823, 0.932, 0.971),
)

#: Table 1, second part: Eigen split, Garg crop, 50 m cap.
EIGEN_50M: tuple[PublishedRow, ...] = (
    _depth("Garg et al.", "MS", 0.169, 1.080, 5.104, 0.273, 0.740, 0.904, 0.962),
    _depth("Monodepth", "MS", 0.140, 0.976, 4.471, 0.232, 0.818, 0.931, 0.969),
    _depth("SfM Learner", "M", 0.201, 1.391, 5.181, 0.264, 0.696, 0.900, 0.966),
    _depth("Vid2Depth", "M", 0.155, 0.927, 4.549, 0.231, 0.781, 0.931, 0.975),
    _depth("DeepFeat-VO", "MS", 0.135, 0.905, 4.366, 0.225, 0.818, 0.937, 0.973),
    _depth("UnDEMoN", "MS", 0.132, 0.884, 4.290, 0.226, 0.827, 0.937, 0.972),
    _depth("Ours D", "MS", 0.129, 0.8344, 4.259, 0.225, 0.827, 0.935, 0.972),
    _depth("Ours D+DIS", "MS", 0.127, 0.8016, 4.161, 0.220, 0.829, 0.938, 0.974),
    _depth("UnDEMoN 2.0", "MS", 0.121, 0.7619, 4.078, 0.215, 0.837, 0.940, 0.974),
)


def _stereo(method: str, *values: float) -> PublishedRow:
    return PublishedRow(method, "MS", dict(zip(STEREO_METRIC_NAMES, values, strict=True)))


#: Table 2: KITTI 2015 stereo split (200 images).
KITTI_STEREO: tuple[PublishedRow, ...] = (
    _stereo("Monodepth", 0.124, 1.388, 6.125, 0.217, 30.272, 0.841, 0.936, 0.975),
    _stereo("Ours Depth", 0.1192, 1.2891, 5.959, 0.214, 30.406, 0.840, 0.937, 0.974),
    _stereo("Ours Depth+DIS", 0.1166, 1.0929, 5.751, 0.209, 30.633, 0.841, 0.939, 0.976),
)

ODOMETRY_SEQUENCES: tuple[str, ...] = ("00", "04", "05", "07")
_ODOMETRY_TABLE: dict[str, tuple[tuple[float, float], ...]] = {
    # method: (t_ate, r_ate) for sequences 00, 04, 05, 07 (3-frame snippets)
    "UnDEMoN 2.0": ((0.0607, 0.0014), (0.0690, 0.0007), (0.0659, 0.0009), (0.0730, 0.0011)),
    "UnDEMoN": ((0.0644, 0.0013), (0.0974, 0.0008), (0.0696, 0.0009), (0.0742, 0.0011)),
    "SfMLearner_noPP": ((0.7366, 0.0040), (1.5521, 0.0027), (0.7260, 0.0036), (0.5255, 0.0036)),
    "SfMLearner_PP": ((0.0479, 0.0044), (0.0913, 0.0027), (0.0392, 0.0036), (0.0345, 0.0036)),
    "VISO2_S": ((0.0429, 0.0006), (0.0949, 0.0010), (0.0470, 0.0004), (0.0393, 0.0004)),
    "VISO_M": ((0.1747, 0.0009), (0.2184, 0.0009), (0.3787, 0.0013), (0.4803, 0.0018)),
}
_ODOMETRY_SUPERVISION = {"UnDEMoN 2.0": "MS", "UnDEMoN": "MS", "SfMLearner_noPP": "M", "SfMLearner_PP": "M"}

#: Table 3: ATE (translation t_ate, rotation r_ate) averaged over 3-frame snippets, per sequence.
ODOMETRY: tuple[PublishedRow, ...] = tuple(
    PublishedRow(
        method,
        _ODOMETRY_SUPERVISION.get(method, "-"),
        {
            f"{seq}/{name}": value
            for seq, pair in zip(ODOMETRY_SEQUENCES, cells, strict=True)
            for name, value in zip(("t_ate", "r_ate"), pair, strict=True)
        },
    )
    for method, cells in _ODOMETRY_TABLE.items()
)


@dataclass(frozen=True)
class PublishedTable:
    """A published table: its rows and the protocol settings (``eval`` keys) its numbers were measured at."""

    caption: str
    rows: tuple[PublishedRow, ...]
    settings: Mapping[str, Any]

    def matches(self, settings: Any) -> bool:
        """Whether an evaluation with ``settings`` (a protocol schema) compares with these rows."""
        return all(getattr(settings, key) == value for key, value in self.settings.items())

    def settings_text(self, keys: Sequence[str] | None = None) -> str:
        """``key=value, ...`` of its settings (of ``keys`` only, when given)."""
        items = [(k, v) for k, v in self.settings.items() if keys is None or k in keys]
        return ", ".join(f"{key}={_text(value)}" for key, value in items)


def _text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


_EIGEN = {"crop": "garg", "min_depth": 1e-3, "median_scaling": False, "gt_source": "lidar_x"}
#: Table 1 (eval=eigen), at the two caps the paper reports.
EIGEN_TABLES: tuple[PublishedTable, ...] = (
    PublishedTable("UnDEMoN 2.0 Table 1, 80 m", EIGEN_80M, {**_EIGEN, "max_depth": 80.0}),
    PublishedTable("UnDEMoN 2.0 Table 1, 50 m", EIGEN_50M, {**_EIGEN, "max_depth": 50.0}),
)
#: Table 2 (eval=kitti_stereo).
KITTI_STEREO_TABLES: tuple[PublishedTable, ...] = (
    PublishedTable(
        "UnDEMoN 2.0 Table 2",
        KITTI_STEREO,
        {"min_depth": 1e-3, "max_depth": 80.0, "stereo_baseline": 0.54},
    ),
)
#: Table 3 (eval=odometry): 3-frame snippets.
ODOMETRY_TABLES: tuple[PublishedTable, ...] = (
    PublishedTable("UnDEMoN 2.0 Table 3", ODOMETRY, {"snippet_length": 3}),
)


def published_rows(tables: Sequence[PublishedTable], settings: Any) -> tuple[PublishedRow, ...]:
    """The rows of the table measured at ``settings``; none when no table was."""
    return next((table.rows for table in tables if table.matches(settings)), ())


def published_caption(tables: Sequence[PublishedTable], settings: Any) -> str:
    """The line above the comparison table: which published table it shows, or that none was measured at
    these settings and where each differs (``max_depth=80 (here 30)``)."""
    table = next((table for table in tables if table.matches(settings)), None)
    if table is not None:
        return f"Published rows: {table.caption} ({table.settings_text()})."
    if not tables:
        return "Published rows: none for this protocol."
    differences = []
    for t in tables:
        keys = [k for k, v in t.settings.items() if getattr(settings, k) != v]
        here = ", ".join(f"{t.settings_text([k])} (here {_text(getattr(settings, k))})" for k in keys)
        differences.append(f"{t.caption} has {here}")
    return f"Published rows: none at these settings; {'; '.join(differences)}."
