"""undemon-table: hand-made sweeps (3 models x 2 seeds) against hand-computed means and stds."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from undemon.cli.table import HIGHER_IS_BETTER, main, t_interval, t_quantile
from undemon.report import DEPTH_METRIC_NAMES

KEYS = list(DEPTH_METRIC_NAMES)
BASE = dict(zip(KEYS, [0.30, 3.0, 7.0, 0.40, 0.60, 0.70, 0.75], strict=True))


def _metrics(delta: float) -> dict[str, float]:
    """BASE made worse by ``delta``: errors + delta, accuracies (δ) - delta."""
    return {k: round(v - delta if k in HIGHER_IS_BETTER else v + delta, 6) for k, v in BASE.items()}


def _write_run(
    job: Path,
    model: str | None,
    seed: int | None,
    test: dict[str, Any],
    baseline: dict[str, Any] | None = None,
) -> Path:
    job.mkdir(parents=True)
    data: dict[str, Any] = {"test": test, "baseline": baseline or BASE}
    if model is not None:
        data["model"] = model
    if seed is not None:
        data["seed"] = seed
    path = job / "metrics.json"
    path.write_text(json.dumps(data))
    return path


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    """A multirun folder: jobs 0..5 = (d, 0), (d, 1), (d_dis, 0), (d_dis, 1), (d_dis_p, 0), (d_dis_p, 1).

    Seed 1 is 0.02 worse than seed 0 in every metric, so each mean is seed 0 worsened by 0.01 and each
    std is sqrt(2 * 0.01^2 / (2 - 1)) = 0.0141421. Seed 0 of d is 0.10 better than BASE, d_dis 0.12,
    d_dis_p 0.14 (the best in every column).
    """
    root = tmp_path / "multirun"
    for job, (model, model_offset) in enumerate([("d", -0.10), ("d_dis", -0.12), ("d_dis_p", -0.14)]):
        for seed in (0, 1):
            _write_run(root / str(2 * job + seed), model, seed, _metrics(model_offset + 0.02 * seed))
    return root


def _md_tables(text: str) -> list[dict[str, list[str]]]:
    """Each markdown table in ``text`` as ``{first cell: other cells}`` of its body rows."""
    tables: list[list[list[str]]] = []
    for line, previous in zip(text.splitlines(), ["", *text.splitlines()], strict=False):
        if line.startswith("|"):
            if not previous.startswith("|"):
                tables.append([])
            tables[-1].append([c.strip() for c in line.strip().strip("|").split("|")])
    return [{r[0]: r[1:] for r in rows[2:]} for rows in tables]


def _md_rows(text: str) -> dict[str, list[str]]:
    """The body rows of the first table (Table 1)."""
    return _md_tables(text)[0]


def test_three_models_two_seeds(sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(sweep)]) == 0
    stdout = capsys.readouterr().out
    md = (sweep / "ablation_table.md").read_text()
    assert stdout == md
    header = [c.strip() for c in md.splitlines()[0].strip("|").split("|")]
    assert header == [
        "Method",
        "Supervision",
        "Runs",
        "Abs Rel",
        "Sq Rel",
        "RMSE",
        "RMSE log",
        "δ<1.25",
        "δ<1.25²",
        "δ<1.25³",
    ]
    rows = _md_rows(md)
    assert list(rows) == ["Train set mean", "Ours D", "Ours D+DIS", "UnDEMoN 2.0"]
    assert rows["Train set mean"][:4] == ["D", "6", "0.3000 ± 0.0000", "3.0000 ± 0.0000"]
    # d: abs_rel 0.20 and 0.22 -> 0.2100 ± 0.0141.
    assert rows["Ours D"][:3] == ["MS", "2", "0.2100 ± 0.0141"]
    # d_dis_p has the lowest errors and the highest accuracies, so all of its cells are bold.
    assert rows["UnDEMoN 2.0"][2:] == [f"**{v:.4f} ± 0.0141**" for v in _metrics(-0.14 + 0.01).values()]
    assert not any("**" in c for c in rows["Ours D+DIS"] + rows["Train set mean"])

    with (sweep / "ablation_table.csv").open() as f:
        table = {r["method"]: r for r in csv.DictReader(f)}
    d_dis = table["Ours D+DIS"]
    assert (d_dis["model"], d_dis["n_runs"], d_dis["seeds"]) == ("d_dis", "2", "0;1")
    assert float(d_dis["rmse_mean"]) == pytest.approx(7.0 - 0.12 + 0.01)
    assert float(d_dis["rmse_std"]) == pytest.approx(0.0141421356, abs=1e-9)
    assert float(table["Train set mean"]["a1_std"]) == 0.0


def test_single_seed_reads_na_and_out_and_format_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "runs"
    _write_run(root / "a", "d", 3, _metrics(0.0))
    out = tmp_path / "elsewhere"
    assert main([str(root), "--out", str(out), "--format", "csv"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ablation_table.csv"]
    assert not (root / "ablation_table.csv").exists()
    row = next(r for r in csv.DictReader(capsys.readouterr().out.splitlines()) if r["model"] == "d")
    assert row["abs_rel_mean"] == "0.3" and row["abs_rel_std"] == "" and row["seeds"] == "3"

    assert main([str(root), "--format", "md"]) == 0
    md = (root / "ablation_table.md").read_text()
    assert _md_rows(md)["Ours D"][2] == "0.3000 ± n/a"
    assert "**" not in md  # a single model has nothing to be best against
    assert "Paired difference" not in md and len(_md_tables(md)) == 1  # nor to be compared with


def test_model_and_seed_fall_back_to_the_hydra_records(tmp_path: Path) -> None:
    root = tmp_path / "multirun"
    # Model from hydra.yaml's runtime choices, seed from config.yaml.
    _write_run(root / "0", None, None, _metrics(0.0))
    (root / "0/.hydra").mkdir()
    (root / "0/.hydra/hydra.yaml").write_text("hydra:\n  runtime:\n    choices:\n      model: d_dis\n")
    (root / "0/.hydra/config.yaml").write_text("seed: 4\nmodel:\n  name: d_dis\n")
    # Model and seed from the command-line overrides.
    _write_run(root / "1", None, None, _metrics(0.02))
    (root / "1/.hydra").mkdir()
    (root / "1/.hydra/overrides.yaml").write_text("- model=d_dis\n- +seed=5\n")
    assert main([str(root)]) == 0
    with (root / "ablation_table.csv").open() as f:
        row = next(r for r in csv.DictReader(f) if r["model"] == "d_dis")
    assert (row["n_runs"], row["seeds"]) == ("2", "4;5")
    assert float(row["abs_rel_mean"]) == pytest.approx(0.31)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "not a readable JSON file"),
        ("[1, 2]", "expected a JSON object"),
        (json.dumps({"model": "d", "seed": 0, "baseline": BASE}), "'test'"),
        (
            json.dumps({"model": "d", "seed": 0, "test": {**BASE, "rmse": None}, "baseline": BASE}),
            "'test.rmse'",
        ),
        (json.dumps({"model": "d", "seed": 0, "test": {**BASE, "a1": True}, "baseline": BASE}), "'test.a1'"),
        (
            json.dumps({"model": "d", "seed": 0, "test": BASE, "baseline": {**BASE, "a3": float("nan")}}),
            "'baseline.a3'",
        ),
        (json.dumps({"model": "e", "seed": 0, "test": BASE, "baseline": BASE}), "model variant 'e'"),
        (json.dumps({"model": "d", "test": BASE, "baseline": BASE}), "'seed' must be an integer"),
    ],
)
def test_bad_metrics_json_is_an_error_naming_the_file(
    sweep: Path, content: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = sweep / "9" / "metrics.json"
    bad.parent.mkdir()
    bad.write_text(content)
    assert main([str(sweep)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: " in err and message in err
    assert not (sweep / "ablation_table.md").exists()


def test_duplicate_model_and_seed_is_an_error(sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _write_run(sweep / "extra", "d", 1, _metrics(0.0))
    assert main([str(sweep)]) == 2
    err = capsys.readouterr().err
    assert str(sweep / "extra" / "metrics.json") in err and str(sweep / "1" / "metrics.json") in err


def test_empty_or_missing_folder_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path)]) == 2
    assert f"{tmp_path}: no metrics.json found" in capsys.readouterr().err
    assert main([str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_a_job_without_metrics_is_named_in_a_warning(sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    failed = sweep / "6"
    (failed / ".hydra").mkdir(parents=True)
    (failed / ".hydra" / "config.yaml").write_text("seed: 2\n")
    assert main([str(sweep)]) == 0
    assert f"warning: {failed}: no metrics.json" in capsys.readouterr().err


def test_significant_figures_cells() -> None:
    from undemon.report import format_significant

    cells = [format_significant(v) for v in (2421.3, 0.000842, 1.0, 0.5, 7, None, float("nan"), "x", True)]
    assert cells == ["2421", "0.000842", "1.00", "0.500", "7", "-", "-", "x", "True"]
    assert format_significant(-12.345, digits=2) == "-12" and format_significant(0.0) == "0"


@pytest.mark.parametrize(
    ("df", "expected"),
    [
        (1, 12.7062047),
        (2, 4.30265273),
        (4, 2.77644511),
        (10, 2.22813885),
        (30, 2.04227246),
        (1000, 1.96233908),
    ],
)
def test_t_quantile_known_answers(df: int, expected: float) -> None:
    assert t_quantile(0.975, df) == pytest.approx(expected, rel=1e-7)
    assert t_quantile(0.025, df) == pytest.approx(-expected, rel=1e-7)


@pytest.mark.parametrize("p", [0.5, 0.6, 0.9, 0.975, 0.999, 1e-6])
def test_t_quantile_matches_the_closed_forms_for_one_and_two_degrees_of_freedom(p: float) -> None:
    assert t_quantile(p, 1) == pytest.approx(-1 / math.tan(math.pi * p), rel=1e-12, abs=1e-15)
    two = (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    assert t_quantile(p, 2) == pytest.approx(two, rel=1e-12, abs=1e-15)


def test_t_quantile_tends_to_the_normal_quantile_and_rejects_bad_arguments() -> None:
    # z + (z^3 + z) / (4 df) + O(df^-2) with z = 1.9599639845 (the Cornish-Fisher expansion): 1.9599642218.
    assert t_quantile(0.975, 1e7) == pytest.approx(1.9599642218, rel=1e-8)
    for p, df in [(0.0, 3), (1.0, 3), (0.5, 0), (0.9, -1)]:
        with pytest.raises(ValueError, match="t_quantile needs"):
            t_quantile(p, df)


def test_t_interval_by_hand() -> None:
    # 1..5: mean 3, sd sqrt(2.5) = 1.5811388, se = sd / sqrt(5) = 0.7071068, t_{0.975,4} = 2.77644511.
    interval = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert interval.mean == 3.0
    assert (interval.low, interval.high) == pytest.approx((3 - 1.9632432, 3 + 1.9632432), abs=1e-7)
    assert interval.excludes_zero
    assert not t_interval([-1.0, 2.0]).excludes_zero
    one = t_interval([0.5])
    assert (one.mean, one.low, one.high, one.excludes_zero) == (0.5, None, None, False)


def _paired_csv(folder: Path) -> dict[str, dict[str, str]]:
    with (folder / "ablation_paired.csv").open() as f:
        return {r["model"]: r for r in csv.DictReader(f)}


def test_paired_differences_by_hand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Three seeds; each run is BASE made worse by an offset, so every error differs by the same amount
    and every δ by its negative. abs_rel (= 0.30 + offset):

    seed        0     1     2    differences to d      mean     sd            half = t · sd / sqrt(3)
    d         0.20  0.22  0.25
    d_dis     0.19  0.20  0.24   -0.01 -0.02 -0.01   -0.01333  0.01/sqrt(3)  4.30265273 · 0.01/3 = 0.0143422
    d_dis_p   0.17  0.18  0.23   -0.03 -0.04 -0.02   -0.03     0.01          4.30265273 · 0.01/sqrt(3)
                                                                             = 0.0248414
    with t_{0.975,2} = 4.30265273: d_dis [-0.0276755, 0.0010088] holds 0, d_dis_p [-0.0548414, -0.0051586]
    does not (bold).
    """
    root = tmp_path / "multirun"
    offsets = {"d": (-0.10, -0.08, -0.05), "d_dis": (-0.11, -0.10, -0.06), "d_dis_p": (-0.13, -0.12, -0.07)}
    for model, per_seed in offsets.items():
        for seed, offset in enumerate(per_seed):
            _write_run(root / f"{model}-{seed}", model, seed, _metrics(offset))
    assert main([str(root)]) == 0
    stdout = capsys.readouterr().out
    md = (root / "ablation_table.md").read_text()
    assert stdout == md  # the CLI prints both tables

    assert "\nPaired difference to Ours D (same seeds, 95 % t-interval)\n" in md
    assert "bold: the interval excludes 0" in md and "δ metrics: higher is better" in md
    table1, paired = _md_tables(md)
    assert list(table1) == ["Train set mean", "Ours D", "Ours D+DIS", "UnDEMoN 2.0"]
    assert list(paired) == ["Ours D+DIS", "UnDEMoN 2.0"]
    d_dis, d_dis_p = paired["Ours D+DIS"], paired["UnDEMoN 2.0"]
    assert d_dis[:2] == ["3", "-0.0133 [-0.0277, 0.0010]"]
    assert d_dis[5] == "0.0133 [-0.0010, 0.0277]"  # a1: the negated differences
    assert d_dis_p[:2] == ["3", "**-0.0300 [-0.0548, -0.0052]**"]
    assert d_dis_p[5:] == ["**0.0300 [0.0052, 0.0548]**"] * 3

    rows = _paired_csv(root)
    assert list(rows) == ["d_dis", "d_dis_p"]
    row = rows["d_dis"]
    assert (row["method"], row["reference_model"], row["n_paired"], row["seeds"], row["unpaired_seeds"]) == (
        "Ours D+DIS",
        "d",
        "3",
        "0;1;2",
        "",
    )
    assert float(row["rmse_diff"]) == pytest.approx(-0.01 / 0.75, abs=1e-9)
    assert float(row["rmse_low"]) == pytest.approx(-0.0276755091, abs=1e-9)
    assert float(row["a3_high"]) == pytest.approx(0.0276755091, abs=1e-9)
    assert float(rows["d_dis_p"]["sq_rel_high"]) == pytest.approx(-0.03 + 0.0248413771, abs=1e-9)


def test_unpaired_seeds_are_left_out_and_counted(tmp_path: Path) -> None:
    """d has seeds 0, 1, 2 and d_dis 0, 1, 3: seeds 2 and 3 are unpaired. d_dis - d over seeds 0 and 1
    is -0.01 and -0.03 in abs_rel: mean -0.02, sd 0.01·sqrt(2), half = t_{0.975,1} · 0.01 = 0.1270620."""
    root = tmp_path / "runs"
    for seed, offset in [(0, 0.0), (1, 0.02), (2, 0.5)]:
        _write_run(root / f"d{seed}", "d", seed, _metrics(offset))
    for seed, offset in [(0, -0.01), (1, -0.01), (3, -0.5)]:
        _write_run(root / f"dis{seed}", "d_dis", seed, _metrics(offset))
    assert main([str(root)]) == 0
    paired = _md_tables((root / "ablation_table.md").read_text())[1]
    assert paired["Ours D+DIS"][:2] == ["2 (unpaired: 2, 3)", "-0.0200 [-0.1471, 0.1071]"]
    row = _paired_csv(root)["d_dis"]
    assert (row["n_paired"], row["seeds"], row["unpaired_seeds"]) == ("2", "0;1", "2;3")
    assert float(row["abs_rel_low"]) == pytest.approx(-0.02 - 0.127062047, abs=1e-8)


def test_one_or_no_common_seed_reads_na(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """d_dis and d_dis_p only, so D+DIS is the reference; with a d_dis_p seed in common the difference is
    known but its interval is not, and without one there is no difference at all."""
    root = tmp_path / "runs"
    _write_run(root / "a", "d_dis", 0, _metrics(0.0))
    _write_run(root / "b", "d_dis", 1, _metrics(0.0))
    _write_run(root / "c", "d_dis_p", 1, _metrics(-0.01))
    assert main([str(root), "--format", "md"]) == 0
    md = (root / "ablation_table.md").read_text()
    assert "Paired difference to Ours D+DIS (same seeds, 95 % t-interval)" in md
    row = _md_tables(md)[1]["UnDEMoN 2.0"]
    assert row == ["1 (unpaired: 0)", *["-0.0100 [n/a]"] * 4, *["0.0100 [n/a]"] * 3]
    assert "**" not in md.split("Paired difference")[1]
    capsys.readouterr()

    (root / "c" / "metrics.json").unlink()
    _write_run(root / "d", "d_dis_p", 7, _metrics(-0.01))
    assert main([str(root), "--format", "csv"]) == 0
    table1 = capsys.readouterr().out
    assert table1 == (root / "ablation_table.csv").read_text()  # stdout is Table 1's CSV alone
    assert _md_tables((root / "ablation_table.md").read_text())  # untouched by --format csv
    row = _paired_csv(root)["d_dis_p"]
    assert (row["n_paired"], row["seeds"], row["unpaired_seeds"]) == ("0", "", "0;1;7")
    assert all(row[f"{k}_{s}"] == "" for k in KEYS for s in ("diff", "low", "high"))
    assert main([str(root), "--format", "md"]) == 0
    assert _md_tables((root / "ablation_table.md").read_text())[1]["UnDEMoN 2.0"] == [
        "0 (unpaired: 0, 1, 7)",
        *["n/a"] * 7,
    ]
