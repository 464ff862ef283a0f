"""Smoke test of ``benchmarks/``: every topic runs end to end at ``--quick`` size, so the scripts never rot.

Nothing here asserts a timing (the figures of a quick run on a shared machine mean nothing); only that
each script runs, fills the keys ``results.json`` promises and prints its tables.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BENCH_DIR = Path(__file__).resolve().parents[1] / "benchmarks"
HEADLINE_KEYS = (
    "dispnet_matmul_fraction",
    "step_overhead_d_dis_p",
    "loader_over_step_rate",
    "eigen_eval_seconds",
)


@pytest.fixture
def bench(monkeypatch: pytest.MonkeyPatch, tiny_dataset: Path):
    """The benchmark modules importable, with the ``tiny`` preset pointed at the session's world."""
    monkeypatch.syspath_prepend(str(BENCH_DIR))
    import bench_common

    monkeypatch.setitem(bench_common.WORLD_OVERRIDES, "tiny", tiny_dataset)
    return bench_common


# Every topic end to end takes minutes on 2 cores: kept out of the default suite, run by `pytest -m slow`.
@pytest.mark.slow
def test_run_all_quick_writes_every_headline_key(
    bench, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import run_all

    out = tmp_path / "results.json"
    monkeypatch.setattr(sys, "argv", ["run_all.py", "--quick", "--out", str(out)])
    run_all.main()

    results = json.loads(out.read_text())
    for key in HEADLINE_KEYS:
        assert isinstance(results[key], float), key
        # "met" is the headline figure held against the target the entry states.
        target = results["targets"][key]
        op, bound = target["target"].split()
        assert target["value"] == results[key]
        assert target["met"] is (results[key] >= float(bound) if op == ">=" else results[key] <= float(bound))
    assert set(results["nets"]["nets"]) == {"dispnet", "disnet", "posenet"}
    assert results["nets"]["nets"]["dispnet"]["params"] == 8_003_016
    assert "error" not in results["train"]["cases"]["d_dis_p@64x128b2"]
    # The prototypes must agree with the project's functions (not a timing: a correctness check).
    proto = results["train"]["prototypes"]["64x128b2"]
    assert set(proto["alternatives"]) == {"ssim → avg_pool2d", "warp_horizontal → gather"}
    # Summation order differs (shifted adds vs pooling); E[x²] - μ² amplifies that to ~1e-5 in SSIM.
    assert proto["alternatives"]["ssim → avg_pool2d"]["max_abs_diff"] < 1e-4
    assert proto["alternatives"]["ssim → avg_pool2d"]["max_abs_grad_diff"] < 1e-5
    assert proto["alternatives"]["warp_horizontal → gather"]["max_abs_diff"] < 1e-4
    assert results["loader"]["cases"]["64x128b2+cached_decode"]["identical_samples"] is True
    assert results["eval"]["case"]["prototype"]["identical_maps"] is True
    assert results["machine"]["cores"] == os.cpu_count()
    printed = capsys.readouterr().out
    for title in (
        "DispNet inference",
        "Training step",
        "Data loader",
        "Eigen evaluation",
        "Issue #8 targets",
    ):
        assert title in printed


def test_only_merges_into_existing_results(bench, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--only eval`` keeps the other sections of an existing file and recomputes the headline."""
    import run_all

    out = tmp_path / "results.json"
    out.write_text(json.dumps({"nets": {"dispnet_matmul_fraction": 0.5}}))
    monkeypatch.setattr(sys, "argv", ["run_all.py", "--quick", "--only", "eval", "--out", str(out)])
    run_all.main()
    results = json.loads(out.read_text())
    assert results["nets"] == {"dispnet_matmul_fraction": 0.5}
    assert results["dispnet_matmul_fraction"] == 0.5
    assert results["targets"]["dispnet_matmul_fraction"]["met"] is False
    assert isinstance(results["eigen_eval_seconds"], float)


def test_repeated_training_case_reports_the_median_run(bench, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--train-runs``: the case is the median run (by overhead), every run listed, failures left out."""
    import bench_train

    fake = iter(
        [
            {"overhead": 1.3, "full": {"median_s": 1.3}, "bare": {"median_s": 1.0}, "tag": "a"},
            {"error": "RuntimeError: boom\ntraceback"},
            {"overhead": 1.1, "full": {"median_s": 1.1}, "bare": {"median_s": 1.0}, "tag": "b"},
            {"overhead": 1.2, "full": {"median_s": 1.2}, "bare": {"median_s": 1.0}, "tag": "c"},
        ]
    )
    monkeypatch.setattr(bench_train.bc, "run_isolated", lambda target, **kwargs: next(fake))
    case = bench_train.repeated_case(4, model_name="d_dis_p")
    assert case["tag"] == "c" and case["overhead"] == 1.2
    assert [r.get("overhead") for r in case["runs"]] == [1.3, None, 1.1, 1.2]
    assert case["runs"][1] == {"error": "RuntimeError: boom"}
    cases = {"x@1x1b1": {"overhead": 1.5}, "x@1x1b1+v": {"overhead": 1.4}, "x@1x1b10": {"overhead": 1.0}}
    assert bench_train.best_case(cases, "x@1x1b1") == "x@1x1b1+v"


def test_scripts_parse_their_options() -> None:
    """Each script's ``--help`` works (argument parsing and imports, in a fresh interpreter)."""
    for script in ("run_all.py", "bench_nets.py", "bench_train.py", "bench_loader.py", "bench_eval.py"):
        proc = subprocess.run(
            [sys.executable, str(BENCH_DIR / script), "--help"], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, proc.stderr
        assert "--quick" in proc.stdout


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_gpu_script_is_valid_bash() -> None:
    proc = subprocess.run(["bash", "-n", str(BENCH_DIR / "gpu.sh")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
