"""Whole-sequence odometry metrics on trajectories with known answers (evo's ATE / RPE, the KITTI devkit's
t_rel / r_rel), and ``eval.py eval=odometry`` reporting them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from model_configs import model_dict

from undemon.eval.pose import (
    kitti_relative_errors,
    quaternion_to_rotation,
    rotation_to_quaternion,
    segment_errors,
    sequence_metrics,
)
from undemon.geometry import pose_vec_to_mat

pytest.importorskip("evo")

LENGTHS = tuple(100.0 * k for k in range(1, 9))


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def poses_from(rotations: list[np.ndarray], positions: np.ndarray) -> torch.Tensor:
    out = np.tile(np.eye(4), (len(positions), 1, 1))
    for i, (r, t) in enumerate(zip(rotations, positions, strict=True)):
        out[i, :3, :3], out[i, :3, 3] = r, t
    return torch.from_numpy(out)


def straight(n: int = 1001) -> torch.Tensor:
    """1 m per frame straight ahead (z), no rotation: a segment of L m ends L + 1 frames later."""
    return poses_from([np.eye(3)] * n, np.stack([np.zeros(n), np.zeros(n), np.arange(n, dtype=float)], 1))


def arc(n: int = 1200, radius: float = 200.0) -> torch.Tensor:
    """1 m per frame along a circle (turning about y), facing along the path: not on one line."""
    theta = np.arange(n) / radius
    positions = np.stack([radius * (1 - np.cos(theta)), 0.1 * np.sin(theta / 3), radius * np.sin(theta)], 1)
    return poses_from([rot_y(t) for t in theta], positions)


def devkit_segments(n: int, lengths=LENGTHS, step: int = 10) -> list[tuple[int, float]]:
    """(first frame, length) of every segment of :func:`straight`: it ends at first + L + 1 < n."""
    return [(f, L) for f in range(0, n, step) for L in lengths if f + int(L) + 1 < n]


def test_constant_scale_error_gives_its_t_rel_and_no_rotation_error() -> None:
    gt = straight()
    pred = gt.clone()
    pred[:, :3, 3] *= 1.1
    t_rel, r_rel, count = kitti_relative_errors(gt, pred)
    segments = devkit_segments(len(gt))
    # Each segment's error is |1 - s| times its end-to-end distance (L + 1 m), divided by L.
    expected = 100.0 * 0.1 * np.mean([(length + 1) / length for _, length in segments])
    assert count == len(segments)
    assert t_rel == pytest.approx(expected, rel=1e-9)
    assert r_rel == pytest.approx(0.0, abs=1e-9)


def test_constant_heading_drift_per_metre_gives_its_r_rel() -> None:
    """The prediction turns by a constant 0.01 deg per metre travelled: r_rel = 1 deg / 100 m (times the
    devkit's (L + 1) / L)."""
    gt = straight()
    rate = math.radians(0.01)
    pred = poses_from([rot_y(rate * i) for i in range(len(gt))], gt[:, :3, 3].numpy())
    _, r_rel, _ = kitti_relative_errors(gt, pred)
    segments = devkit_segments(len(gt))
    expected = 100.0 * math.degrees(rate) * np.mean([(length + 1) / length for _, length in segments])
    assert r_rel == pytest.approx(expected, rel=1e-6)


def test_lateral_drift_per_metre_is_t_rel_and_vanishes_after_sim3_alignment() -> None:
    """Drifting 2 cm sideways per metre on a straight road: t_rel = 2 % (times (L+1)/L); the drifted path
    is still a straight line, i.e. a rotated and scaled copy of the GT on an arc-free road, so the
    alignment-based metrics need a curved path (next test)."""
    gt = straight()
    pred = gt.clone()
    pred[:, 0, 3] = 0.02 * gt[:, 2, 3]
    t_rel, _, _ = kitti_relative_errors(gt, pred)
    expected = 2.0 * np.mean([(length + 1) / length for _, length in devkit_segments(len(gt))])
    assert t_rel == pytest.approx(expected, rel=1e-9)
    # A straight line has no defined Umeyama rotation: those metrics are None, t_rel is still given.
    values = sequence_metrics(gt, pred)
    assert values["ate"] is None and values["t_rel"] == pytest.approx(expected)


def test_sim3_alignment_removes_a_global_similarity() -> None:
    """A prediction that is the GT moved, rotated and scaled by 0.8 as a whole: Sim(3)-aligned ATE and
    RPE are 0, the Sim(3) scale is 1/0.8, t_rel is 20 % times chord/L and back to 0 after the scale."""
    gt = arc()
    similarity = np.eye(4)
    similarity[:3, :3], similarity[:3, 3] = rot_y(0.3) * 0.8, (5.0, -1.0, 2.0)
    pred = torch.from_numpy(similarity) @ gt
    pred[:, :3, :3] = torch.from_numpy(rot_y(0.3)) @ gt[:, :3, :3]  # rotations stay rotations
    values = sequence_metrics(gt, pred)
    assert values["ate"] == pytest.approx(0.0, abs=1e-8)
    assert values["rpe_trans"] == pytest.approx(0.0, abs=1e-8)
    assert values["rpe_rot"] == pytest.approx(0.0, abs=1e-6)
    assert values["scale"] == pytest.approx(1.25, rel=1e-9)
    assert values["ate_se3"] > 1.0  # the scale is wrong metrically
    errors = segment_errors(gt, pred)
    chords = []
    for first in range(0, len(gt), 10):
        for length in LENGTHS:
            last = first + int(length) + 1
            if last < len(gt):
                chords.append(float((gt[last, :3, 3] - gt[first, :3, 3]).norm()) / length)
    assert len(errors) == len(chords)
    assert values["t_rel"] == pytest.approx(20.0 * np.mean(chords), rel=1e-6)
    assert values["r_rel"] == pytest.approx(0.0, abs=1e-6)
    assert values["t_rel_scaled"] == pytest.approx(0.0, abs=1e-6)
    assert values["length"] == pytest.approx(len(gt) - 1, rel=1e-3) and values["segments"] == len(errors)


def test_a_rigid_motion_of_the_whole_trajectory_costs_nothing_after_se3_alignment() -> None:
    gt = arc(400)
    motion = pose_vec_to_mat(torch.tensor([[3.0, 0.5, -2.0, 0.1, 0.4, -0.2]], dtype=torch.float64))[0]
    values = sequence_metrics(gt, motion @ gt, lengths=(100.0,))
    assert values["ate_se3"] == pytest.approx(0.0, abs=1e-8) and values["ate"] == pytest.approx(0.0, abs=1e-8)
    assert values["t_rel"] == pytest.approx(0.0, abs=1e-8) and values["scale"] == pytest.approx(1.0)


def test_a_short_sequence_has_no_segments() -> None:
    gt = arc(50)
    assert kitti_relative_errors(gt, gt) == (None, None, 0)
    assert sequence_metrics(gt, gt)["t_rel"] is None


def test_quaternions_round_trip_through_kornia() -> None:
    for vec in ([0, 0, 0, 0.3, -0.2, 2.5], [0, 0, 0, 0.0, 3.1, 0.0], [0, 0, 0, 0, 0, 0]):
        rotation = pose_vec_to_mat(torch.tensor([vec], dtype=torch.float64))[0, :3, :3]
        quaternion = rotation_to_quaternion(rotation)
        assert quaternion[3] >= 0 and math.isclose(sum(q * q for q in quaternion), 1.0)
        torch.testing.assert_close(quaternion_to_rotation(quaternion), rotation, atol=1e-12, rtol=0)


# --------------------------------------------------------------------------------------------------
# eval.py eval=odometry
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def odometry_checkpoint(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Path:
    """An (untrained) d_dis_p checkpoint that records the tiny world as its training data."""
    from undemon.model import UnDEMoN

    torch.manual_seed(0)
    data = {
        "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset"},
        "root": str(tiny_dataset),
        "synthetic": {"preset": "tiny", "seed": 0},
        "num_frames": 3,
    }
    model = UnDEMoN(model=model_dict("d_dis_p"), height=64, width=192, num_frames=3, data=data)
    path = tmp_path_factory.mktemp("odom_ckpt") / "last.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, path)
    return path


@pytest.mark.slow
def test_eval_py_odometry_reports_whole_sequence_metrics(
    repo_root: Path, odometry_checkpoint: Path, tiny_dataset: Path, tmp_path: Path
) -> None:
    """``python eval.py ckpt_path=C eval=odometry`` without data=: the checkpoint's world, whole-sequence
    ATE / RPE / t_rel / r_rel in eval_metrics.json, sequence_metrics.csv and metrics.md."""
    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            str(repo_root / "eval.py"),
            f"ckpt_path={odometry_checkpoint}",
            "eval=odometry",
            "eval.segment_lengths=[1,2]",
            "eval.segment_step=1",
            "num_workers=0",
            f"paths.data_dir={tmp_path / 'data'}",
            f"hydra.run.dir={out}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    assert report["data_root"] == str((tiny_dataset / "odometry").resolve())
    assert report["info"]["data_from"] == "checkpoint"
    sequence = report["sequences"]["09"]
    assert sequence["frames"] == 5 and sequence["segments"] > 0
    assert sequence["t_rel"] > 0 and sequence["r_rel"] >= 0
    assert (out / "sequence_metrics.csv").read_text().startswith("sequence,frames,ate,")
    assert "## Whole sequences" in done.stdout and "t_rel (%)" in done.stdout
    assert not (tmp_path / "data").exists()  # no world was generated: the checkpoint's was used


# --------------------------------------------------------------------------------------------------
# eval.py / predict.py: the data of the checkpoint, the missing key, --help
# --------------------------------------------------------------------------------------------------


def _run(repo_root: Path, script: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(repo_root / script), *args], capture_output=True, text=True, timeout=120
    )


def test_eval_py_without_ckpt_path_names_the_key_in_one_line(repo_root: Path, tmp_path: Path) -> None:
    done = _run(repo_root, "eval.py", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 1
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: config key 'ckpt_path': is required"), done.stderr
    assert not (tmp_path / "run" / "eval_metrics.json").exists()


@pytest.mark.parametrize(("script", "groups"), [("eval.py", ["data", "eval", "paths"]), ("predict.py", [])])
def test_help_lists_only_the_scripts_own_groups(repo_root: Path, script: str, groups: list[str]) -> None:
    done = _run(repo_root, script, "--help")
    assert done.returncode == 0, done.stderr
    section = done.stdout.split("== Configuration groups ==", 1)[1].split("== Config ==", 1)[0]
    listed = [
        line.split(":", 1)[0] for line in section.strip().splitlines() if ": " in line and line[0] != "("
    ]
    assert listed == groups, section
    if groups:
        options = {p.stem for p in (repo_root / "conf" / "eval").glob("*.yaml")}
        assert f"eval: {', '.join(sorted(options))}" in section
    for train_only in ("model:", "trainer:", "callbacks:", "logger:", "debug:", "hparams_search:"):
        assert train_only not in section


def test_the_checkpoints_data_is_evaluated_and_data_keys_change_it(
    odometry_checkpoint: Path, tiny_dataset: Path, tmp_path: Path
) -> None:
    from omegaconf import OmegaConf

    from undemon.eval.runner import data_override_argv, run_from_config

    cfg = OmegaConf.create(
        {
            "ckpt_path": str(odometry_checkpoint),
            "data": None,
            "data_overrides": {},
            "eval": {"protocol": "eigen"},
            "num_workers": 0,
        }
    )
    report = run_from_config(cfg, tmp_path / "a")
    assert report["data_root"] == str((tiny_dataset / "raw").resolve()) and report["protocol"] == "eigen"
    # data.KEY=V without data= changes the stored config (a mistyped key is named).
    assert data_override_argv(["eval.py", "ckpt_path=C", "data.root=/x"]) == [
        "eval.py",
        "ckpt_path=C",
        "++data_overrides.root=/x",
    ]
    assert data_override_argv(["eval.py", "data=synthetic", "data.root=/x"])[2] == "data.root=/x"
    cfg.data_overrides = {"hieght": 1}
    with pytest.raises(Exception, match=r"data\.hieght"):
        run_from_config(cfg, tmp_path / "b")


def test_a_checkpoint_without_its_data_asks_for_data(odometry_checkpoint: Path, tmp_path: Path) -> None:
    from omegaconf import OmegaConf

    from undemon.errors import ConfigError
    from undemon.eval.runner import run_from_config

    old = torch.load(odometry_checkpoint, weights_only=True)
    del old["hyper_parameters"]["data"]
    path = tmp_path / "old.ckpt"
    torch.save(old, path)
    cfg = OmegaConf.create(
        {"ckpt_path": str(path), "data": None, "eval": {"protocol": "eigen"}, "num_workers": 0}
    )
    with pytest.raises(ConfigError, match=r"config key 'data': .*old.ckpt does not record the data"):
        run_from_config(cfg, tmp_path / "out")
    assert not (tmp_path / "out").exists()
