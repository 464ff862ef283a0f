"""Smoke test of ``benchmarks/``: every topic runs end to end at ``--quick`` size, so the scripts never rot.

Nothing here asserts a timing (the figures of a quick run on a shared machine mean nothing); only that
each script runs, fills the keys ``results.json`` promises, checks what it compares and prints its
tables.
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
    "gt_speedup_vs_reference",
    "dispnet_fp32_fraction",
    "dispnet_bf16_fraction",
    "step_overhead_d_dis_p_eager",
    "step_overhead_stereo_folder",
    "loader_over_step_rate",
    "eigen_eval_seconds",
    "bench_seconds",
)


@pytest.fixture
def bench(monkeypatch: pytest.MonkeyPatch, tiny_dataset: Path):
    """The benchmark modules importable, with the ``tiny`` preset pointed at the session's world."""
    monkeypatch.syspath_prepend(str(BENCH_DIR))
    import bench_common

    monkeypatch.setitem(bench_common.WORLD_OVERRIDES, "tiny", tiny_dataset)
    return bench_common


# Every topic end to end takes a minute or two on 2 cores: kept out of the default suite.
@pytest.mark.slow
def test_run_all_quick_writes_every_headline_key(
    bench, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import run_all

    out = tmp_path / "results.json"
    run_all.main(["--quick", "--out", str(out)])

    results = json.loads(out.read_text())
    for key in HEADLINE_KEYS:
        assert isinstance(results[key], float), key
        # "met" is the headline figure held against the target the entry states.
        target = results["targets"][key]
        op, bound = target["target"].split()
        assert target["value"] == results[key]
        assert target["met"] is (results[key] >= float(bound) if op == ">=" else results[key] <= float(bound))
    assert results["targets"]["bench_seconds"]["target"] == "<= 120"
    assert set(results["nets"]["nets"]) == {"dispnet", "disnet", "posenet"}
    assert results["nets"]["nets"]["dispnet"]["params"] == 8_003_016
    # Every backend measured went through the product's check against the plain network.
    for variant, case in results["nets"]["inference"].items():
        assert "error" not in case, variant
        assert case["b1"]["max_abs_diff_vs_fp32"] <= 1e-3, variant
    assert "error" not in results["train"]["cases"]["d_dis_p@64x128b2"]
    assert "error" not in results["train"]["cases"]["d_dis@64x128b1+stereo_folder"]
    assert set(results["train"]["losses"]["64x128b2"]["terms"]) == {"L1ap", "L2ap", "L3ap", "Lds", "Llr"}
    assert results["loader"]["cases"]["64x128b2+cache"]["identical_samples"] is True
    reference = results["eval"]["reference"]
    assert reference["gt_reference"]["identical_maps"] == {"lidar_x": True, "camera_z": True}
    assert reference["cache_reference"]["identical_after_load"] is True
    assert results["machine"]["cores"] == os.cpu_count()
    printed = capsys.readouterr().out
    for title in ("DispNet inference", "Training step", "Data loader", "LiDAR ground truth", "Targets"):
        assert title in printed
    markdown = subprocess.run(
        [sys.executable, str(BENCH_DIR / "run_all.py"), "--markdown", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert markdown.returncode == 0, markdown.stderr
    assert "| gt_speedup_vs_reference" in markdown.stdout and "`python" in markdown.stdout


def test_only_merges_into_existing_results(bench, tmp_path: Path) -> None:
    """``--only eval`` keeps the other sections of an existing file and recomputes the headline."""
    import run_all

    out = tmp_path / "results.json"
    out.write_text(json.dumps({"nets": {"dispnet_fp32_fraction": 0.5}, "bench_seconds": 700.0}))
    run_all.main(["--quick", "--only", "eval", "--out", str(out)])
    results = json.loads(out.read_text())
    assert results["nets"] == {"dispnet_fp32_fraction": 0.5}
    assert results["dispnet_fp32_fraction"] == 0.5
    assert results["targets"]["dispnet_fp32_fraction"]["met"] is False
    assert results["bench_seconds"] == 700.0  # a partial run does not replace the whole run's time
    assert isinstance(results["gt_speedup_vs_reference"], float)
    assert results["eval"]["reference"]["gt_reference"]["identical_maps"]["lidar_x"] is True


def test_median_run_reports_every_run(bench) -> None:
    """Repeated cases: the median run (by the key), every run listed, failures left out of the median."""
    runs = [
        {"overhead": 1.3, "tag": "a"},
        {"error": "RuntimeError: boom\ntraceback"},
        {"overhead": 1.1, "tag": "b"},
        {"overhead": 1.2, "tag": "c"},
    ]
    case = bench.median_run(runs, "overhead")
    assert case["tag"] == "c" and case["overhead"] == 1.2
    assert [r.get("overhead") for r in case["runs"]] == [1.3, None, 1.1, 1.2]
    assert case["runs"][1] == {"error": "RuntimeError: boom"}
    assert bench.median_run([{"error": "x"}], "overhead") == {"error": "x"}


def test_scripts_parse_their_options() -> None:
    """Each script's ``--help`` works (argument parsing and imports, in a fresh interpreter)."""
    scripts = [
        "run_all.py",
        "bench_nets.py",
        "bench_train.py",
        "bench_loader.py",
        "bench_eval.py",
        "bench_kitti.py",
        "time_to_quality.py",
    ]
    for script in [*scripts, "bench_gpu.py"]:
        proc = subprocess.run(
            [sys.executable, str(BENCH_DIR / script), "--help"], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, proc.stderr
        assert "--quick" in proc.stdout or "--dry-run" in proc.stdout or "--commit" in proc.stdout


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_gpu_script_is_valid_bash() -> None:
    proc = subprocess.run(["bash", "-n", str(BENCH_DIR / "gpu.sh")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_gpu_script_dry_run_on_the_cpu(tiny_dataset: Path, tmp_path: Path) -> None:
    """``gpu.sh --dry-run`` runs every row, the KITTI-size loader, the projection and the JSON on the CPU
    (the GPU rows themselves need a GPU), with trainer=gpu's switches read from the composed config."""
    data = tmp_path / "bench"
    (data / "synthetic").mkdir(parents=True)
    (data / "synthetic" / "tiny").symlink_to(tiny_dataset)
    out = tmp_path / "gpu.json"
    env = {**os.environ, "UNDEMON_BENCH_DATA": str(data), "PYTHON": sys.executable, "BUDGET": "600"}
    proc = subprocess.run(
        ["bash", str(BENCH_DIR / "gpu.sh"), "--dry-run", "--json", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    sys.path.insert(0, str(BENCH_DIR))
    import bench_gpu

    results = json.loads(out.read_text())
    assert results["dry_run"] is True
    assert list(results["rows"]) == [f"b{batch} {name}" for batch, name in bench_gpu.ROWS]
    for label, row in results["rows"].items():
        assert row.get("steps_per_s", 0) > 0, (label, row)
    assert results["trainer_gpu"]["train_case"] == {
        "precision": "bf16-mixed",
        "channels_last": True,
        "compile_nets": True,
        "compile_losses": True,
        "benchmark": True,
    }
    assert results["loader"]["samples_per_s"] > 0 and results["loader"]["native_size"] == [375, 1242]
    assert results["projection"]["row"] == "b4 trainer=gpu" and results["projection"]["hours"] > 0
    assert "projected wall time of the 240000-iteration paper recipe" in proc.stdout
    assert "DRY RUN" in proc.stdout


def test_time_to_quality_reads_the_first_validation_below_the_target(bench, tmp_path: Path) -> None:
    """Known answer: three runs' curves written as a RunClock run writes them; the figure is the
    training CPU-seconds (validations' CPU taken out) at the first val abs rel <= 0.5 x baseline, the
    median over runs, a run that never gets there counting as infinitely slow; the other figures of the
    results file stay."""
    import time_to_quality
    from torch.utils.tensorboard import SummaryWriter

    curves = {  # seed: [(step, val abs rel, cpu s, validation cpu s)]
        0: [(50, 0.20, 60.0, 5.0), (100, 0.12, 120.0, 10.0), (150, 0.10, 180.0, 15.0)],
        1: [(50, 0.30, 70.0, 4.0), (100, 0.135, 140.0, 8.0), (150, 0.13, 210.0, 12.0)],
        2: [(50, 0.30, 60.0, 5.0), (100, 0.25, 120.0, 10.0), (150, 0.20, 180.0, 15.0)],
    }
    run_dirs = []
    for seed, points in curves.items():
        run_dir = tmp_path / f"s{seed}"
        writer = SummaryWriter(str(run_dir / "tensorboard"))
        for step, abs_rel, cpu, validation in points:
            writer.add_scalar("val/abs_rel", abs_rel, step)
            writer.add_scalar("time/cpu_seconds", cpu, step)
            writer.add_scalar("time/validation_cpu_seconds", validation, step)
        writer.close()
        (run_dir / "metrics.json").write_text(json.dumps({"seed": seed, "baseline": {"abs_rel": 0.28}}))
        run_dirs.append(str(run_dir))
    out = tmp_path / "results.json"
    out.write_text(json.dumps({"bench_seconds": 700.0}))
    time_to_quality.main([*run_dirs, "--commit", "abc123", "--out", str(out)])
    results = json.loads(out.read_text())
    # target 0.14: seed 0 at step 100 (120 - 10), seed 1 at step 100 (140 - 8), seed 2 never.
    runs = results["time_to_quality_detail"]["runs"]
    assert [r["train_cpu_seconds"] for r in runs] == [110.0, 132.0, None]
    assert results["time_to_quality"] == 132.0
    assert results["time_to_quality_detail"]["commit"] == "abc123"
    assert results["bench_seconds"] == 700.0
