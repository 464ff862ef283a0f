"""End to end on the KITTI-shaped trees: the paper's recipe trains ``d``, ``d_dis`` and
``d_dis_p`` on the filtered shipped lists and writes metrics.json; eval.py evaluates the Eigen, KITTI 2015
and odometry protocols on them. Slow tests; the network input is reduced to 64x192 for the CPU.

The Eigen evaluation here covers the part of the 697-line list the test world holds (the first drive's
first and last listed frames); ``python benchmarks/bench_kitti.py`` evaluates all 697 lines.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from undemon.kitti.splits import parse_split_file

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

#: The paper's recipe shrunk for the CPU: reduced input size, batch 2, two steps, validation at the end.
CPU = (
    "experiment=paper_kitti",
    "trainer=cpu",
    "data.height=64",
    "data.width=192",
    "data.batch_size=2",
    "data.num_workers=0",
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
    "trainer.num_sanity_val_steps=0",
    "trainer.log_every_n_steps=1",
    "trainer.enable_progress_bar=false",
    "callbacks.progress_bar=null",
    "callbacks.image_grids=null",
)


def python(script: str, *overrides: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(REPO / script), *overrides],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


@pytest.fixture(scope="module")
def trained(kitti_world: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``python train.py experiment=paper_kitti ...`` for the three ablations; their run directories."""
    runs = {}
    base = tmp_path_factory.mktemp("paper_kitti")
    for model in ("d", "d_dis", "d_dis_p"):
        out = base / model
        done = python(
            "train.py",
            *CPU,
            f"model={model}",
            f"data.root={kitti_world / 'raw'}",
            "data.train_split=splits/eigen_full/train_files.txt",
            "data.val_split=splits/eigen_full/val_files.txt",
            "data.test_split=splits/eigen/test_files.txt",
            f"paths.data_dir={base / 'data'}",
            f"paths.log_dir={base / 'logs'}",
            f"hydra.run.dir={out}",
        )
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        runs[model] = out
    return runs


@pytest.mark.parametrize("model", ["d", "d_dis", "d_dis_p"])
def test_the_paper_recipe_trains_on_the_kitti_shaped_tree(trained: dict[str, Path], model: str) -> None:
    result = json.loads((trained[model] / "metrics.json").read_text())
    assert result["model"] == model and result["steps"] == 2
    # The recipe tests the last weights, and says which file they are.
    assert result["test_ckpt"] == "last"
    assert result["tested_ckpt"] == str(trained[model] / "checkpoints" / "last.ckpt")
    assert set(result["test"]) >= {"abs_rel", "rmse", "a1"} and result["test"]["abs_rel"] is not None
    assert result["baseline"]["abs_rel"] is not None  # the train set mean of the LiDAR ground truth
    assert result["protocol"]["gt_source"] == "lidar_x" and result["protocol"]["crop"] == "garg"


def test_eval_py_on_the_covered_eigen_lines(
    trained: dict[str, Path], kitti_world: Path, tmp_path: Path
) -> None:
    split = kitti_world / "raw/splits/eigen/test_files.txt"
    out = tmp_path / "eigen"
    done = python(
        "eval.py",
        f"ckpt_path={trained['d_dis_p'] / 'checkpoints/last.ckpt'}",
        "data=kitti_eigen",
        f"data.root={kitti_world / 'raw'}",
        f"split={split}",
        "num_workers=0",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={out}",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    assert report["counts"]["num_images"] == len(parse_split_file(split))
    assert set(report["metrics"]) == {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}


def test_eval_py_kitti_stereo_on_its_tree(
    trained: dict[str, Path], kitti_world: Path, tmp_path: Path
) -> None:
    out = tmp_path / "stereo"
    done = python(
        "eval.py",
        f"ckpt_path={trained['d'] / 'checkpoints/last.ckpt'}",
        "data=kitti_stereo",
        "eval=kitti_stereo",
        f"data.root={kitti_world / 'kitti_stereo'}",
        f"split={kitti_world / 'kitti_stereo/splits/kitti_stereo/test_files.txt'}",
        "num_workers=0",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={out}",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    assert "d1_all" in report["metrics"] and report["counts"]["num_images"] == 2


def test_eval_py_odometry_on_its_tree(trained: dict[str, Path], kitti_world: Path, tmp_path: Path) -> None:
    out = tmp_path / "odometry"
    done = python(
        "eval.py",
        f"ckpt_path={trained['d_dis_p'] / 'checkpoints/last.ckpt'}",
        "data=kitti_odometry",
        "eval=odometry",
        "eval.snippet_length=3",
        f"data.root={kitti_world / 'odometry'}",
        f"split={kitti_world / 'odometry/splits/odometry/test_files_09.txt'}",
        "num_workers=0",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={out}",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    assert {"ate_aligned", "ate_metric", "re"} <= set(report["metrics"])
