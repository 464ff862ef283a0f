"""End to end: ground truth fed back through ``evaluate`` on the tiny synthetic world, and ``eval.py``."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from model_configs import model_dict
from oracles import ORACLE, DisparityOracle
from PIL import Image
from torch import Tensor, nn

from undemon.config import EigenConfig, EvalRuntimeConfig, KittiStereoConfig, OdometryConfig
from undemon.errors import ConfigError, DataError
from undemon.eval.published import (
    EIGEN_TABLES,
    KITTI_STEREO_TABLES,
    ODOMETRY_TABLES,
    published_caption,
    published_rows,
)
from undemon.eval.runner import evaluate, run_from_config
from undemon.geometry import mat_to_pose_vec
from undemon.kitti.calib import load_raw_calib
from undemon.kitti.files import read_poses, read_uint16_png
from undemon.kitti.frames import source_offsets, target_position
from undemon.kitti.splits import parse_split_file
from undemon.report import comparison_table

# The tiny world is 128 x 416. 64 x 192 is a ~2.2x downsample like KITTI's 375 x 1242 at 256 x 512;
# 128 x 384 a mild one.
MODEL_SIZE = (64, 192)
MILD_SIZE = (128, 384)


class PoseOracle(nn.Module):
    """A "PoseNet" returning the exact ``T_{target→source}`` of consecutive windows: sources (t-1, t+1)
    with 3 frames, (t+1) with 2, the windows' targets being frames 1, 2, … (3 frames) or 0, 1, … (2)."""

    def __init__(self, poses: np.ndarray, num_frames: int = 3) -> None:
        super().__init__()
        self.poses = torch.as_tensor(poses, dtype=torch.float64)
        self.num_frames = num_frames
        self.offsets = source_offsets(num_frames)
        self.next_target = target_position(num_frames)

    def forward(self, x: Tensor) -> Tensor:
        out = []
        for _ in range(x.shape[0]):
            t = self.next_target
            rel = [torch.linalg.solve(self.poses[t + o], self.poses[t]) for o in self.offsets]
            out.append(mat_to_pose_vec(torch.stack(rel)))
            self.next_target += 1
        return torch.stack(out).float()


def to_model_resolution(disp_fraction: np.ndarray, size: tuple[int, int] = MODEL_SIZE) -> Tensor:
    maps = torch.from_numpy(disp_fraction)[None, None]
    return F.interpolate(maps, size=size, mode="bilinear", align_corners=False)[0, 0]


def dense_gt_disparities(raw: Path, size: tuple[int, int] = MODEL_SIZE) -> Tensor:
    """``[N, h, w]`` disparity (fraction of width) from each test frame's dense GT depth: d = f·B/(z·W);
    the sky (no depth, at infinity) gets disparity 0; resized to ``size``."""
    out = []
    for entry in parse_split_file(raw / "splits" / "test_files.txt"):
        calib = load_raw_calib(raw / entry.folder.split("/")[0])
        depth = read_uint16_png(
            raw / entry.folder / "proj_depth/groundtruth/image_02" / f"{entry.frame:010d}.png"
        )
        disp = (
            np.where(depth > 0, calib.focal * calib.baseline / np.maximum(depth, 1e-6), 0.0) / depth.shape[1]
        )
        out.append(to_model_resolution(disp.astype(np.float32), size))
    return torch.stack(out)


def test_gt_disparity_through_the_eigen_evaluation(tiny_dataset: Path, tmp_path: Path) -> None:
    raw = tiny_dataset / "raw"
    split = raw / "splits" / "test_files.txt"
    disparities = dense_gt_disparities(raw)
    results = {}
    for gt in ("dense", "camera_z", "lidar_x"):
        runtime = EvalRuntimeConfig(
            save_predictions=True, gt_cache_dir=str(tmp_path / "cache"), backend=ORACLE
        )
        report = evaluate(
            DisparityOracle(disparities),
            raw,
            split,
            EigenConfig(gt_source=gt),
            tmp_path / gt,
            size=MODEL_SIZE,
            runtime=runtime,
        )
        results[gt] = report["metrics"]["abs_rel"]
    # Same depth maps as the prediction came from: only the resize to 64x192 and back remains.
    assert results["dense"] < 0.01
    # Camera-z LiDAR GT: on 64x208 images a point sits up to half a pixel off its pixel centre, which on the
    # road (depth changing fast with the row) is a few % of depth; at native resolution this floor alone is
    # abs rel 0.014. KITTI-sized images (and the 160x512 presets) are well under 0.01.
    assert results["camera_z"] < 0.025
    # The protocol's LiDAR-x GT is ~0.27 m further away than the camera: a few % more.
    assert results["lidar_x"] > results["camera_z"] + 0.01

    out = tmp_path / "lidar_x"
    saved = np.load(out / "disparities.npy")
    assert saved.shape == (len(disparities), *MODEL_SIZE) and saved.dtype == np.float32
    np.testing.assert_array_equal(saved, disparities.numpy())  # split order, model resolution
    report = json.loads((out / "eval_metrics.json").read_text())
    assert report["split_file"] == str(split.resolve()) and report["data_root"] == str(raw.resolve())
    assert report["settings"]["gt_source"] == "lidar_x" and report["settings"]["crop"] == "garg"
    with open(out / "per_image.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["frame"]) for r in rows] == [e.frame for e in parse_split_file(split)]
    assert "UnDEMoN 2.0" in (out / "metrics.md").read_text()


@pytest.fixture(scope="module")
def tiny_hd_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from undemon.synth.writer import generate

    return generate(tmp_path_factory.mktemp("synthetic") / "tiny_hd", preset="tiny_hd", seed=0)


def test_gt_disparity_at_native_size_meets_the_camera_depth_target(
    tiny_hd_dataset: Path, tmp_path: Path
) -> None:
    """The oracle check: GT disparity at the native 256x832 through the Eigen protocol."""
    raw = tiny_hd_dataset / "raw"
    split = raw / "splits" / "test_files.txt"
    native = (256, 832)
    disparities = dense_gt_disparities(raw, native)
    results = {}
    for gt in ("dense", "camera_z", "lidar_x"):
        runtime = EvalRuntimeConfig(gt_cache_dir=str(tmp_path / "cache"), backend=ORACLE)
        settings = EigenConfig(gt_source=gt)
        report = evaluate(
            DisparityOracle(disparities), raw, split, settings, tmp_path / gt, size=native, runtime=runtime
        )
        results[gt] = report["metrics"]["abs_rel"]
    # The disparity is the dense GT itself: only the uint16 depth quantisation remains.
    assert results["dense"] < 1e-3
    # What remains for the LiDAR scan in camera depth: points up to half a pixel off the pixel centre they
    # are rounded to, and points the LiDAR sees behind an occluder's edge (0.27 m of parallax).
    assert results["camera_z"] < 0.01
    # The protocol's LiDAR-x depth is measured from 0.27 m behind the cameras: several % further.
    assert results["lidar_x"] > 0.02


def test_gt_disparity_through_the_stereo_evaluation(tiny_dataset: Path, tmp_path: Path) -> None:
    root = tiny_dataset / "kitti_stereo"
    split = root / "test_files.txt"
    disparities = []
    for entry in parse_split_file(split):
        # disp_occ_0 has every surface pixel; evaluated against the non-occluded disp_noc_0 (protocol).
        occ = read_uint16_png(root / "training" / "disp_occ_0" / f"{entry.frame:06d}_10.png")
        disparities.append(to_model_resolution(occ / occ.shape[1], MILD_SIZE))
    oracle = DisparityOracle(torch.stack(disparities))
    runtime = EvalRuntimeConfig(backend=ORACLE)
    report = evaluate(oracle, root, split, KittiStereoConfig(), tmp_path, size=MILD_SIZE, runtime=runtime)
    # Only the bilinear resize to model resolution and back blurs depth edges: a few bad pixels there
    # (about 1.6 % at the 2.2x downsample of MODEL_SIZE, where the pixels next to each edge go wrong).
    assert report["metrics"]["d1_all"] < 1.0
    assert report["counts"] == {"num_images": len(disparities), "num_skipped": 0}


@pytest.mark.parametrize(("num_frames", "snippet_length"), [(3, 3), (3, 5), (2, 2), (2, 3)])
def test_gt_poses_through_the_odometry_evaluation(
    tiny_dataset: Path, tmp_path: Path, num_frames: int, snippet_length: int
) -> None:
    """Exact poses give zero error and the GT trajectory, for 3-frame (target in the middle) and 2-frame
    (target first) PoseNets, snippets of the window's length (one pass each) or chained."""
    root = tiny_dataset / "odometry"
    poses = read_poses(root / "poses" / "09.txt")
    report = evaluate(
        None,
        root,
        root / "test_files_09.txt",
        OdometryConfig(snippet_length=snippet_length),
        tmp_path,
        posenet=PoseOracle(poses, num_frames),
        size=MODEL_SIZE,
        runtime=EvalRuntimeConfig(batch_size=2, num_workers=0),
    )
    metrics = report["metrics"]
    assert metrics["ate_aligned"] < 1e-5 and metrics["ate_metric"] < 1e-5 and metrics["re"] < 1e-5
    assert report["counts"]["num_images"] == len(poses) - snippet_length + 1
    # The chained trajectory is the GT one, in the first frame.
    gt_in_first = np.linalg.solve(poses[0], poses)
    np.testing.assert_allclose(read_poses(tmp_path / "trajectory_09_pred.kitti.txt"), gt_in_first, atol=1e-5)
    assert (tmp_path / "trajectory_09.png").is_file() and (tmp_path / "trajectory_09_gt.tum.txt").is_file()


# --------------------------------------------------------------------------------------------------
# eval.py
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint in the layout train.py writes (Lightning: state_dict + plain hyper_parameters)."""
    from undemon.model import UnDEMoN

    torch.manual_seed(0)
    model = UnDEMoN(model=model_dict("d"), height=MODEL_SIZE[0], width=MODEL_SIZE[1], num_frames=1)
    path = tmp_path_factory.mktemp("ckpt") / "last.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, path)
    return path


def run_eval(repo_root: Path, *overrides: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(repo_root / "eval.py"), *overrides],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=repo_root,
    )


OUR_FILES = ("eval_metrics.json", "per_image.csv", "metrics.md", "disparities.npy")


@pytest.mark.slow
def test_eval_cli_writes_the_results(
    repo_root: Path, tiny_dataset: Path, checkpoint: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    done = run_eval(
        repo_root,
        f"ckpt_path={checkpoint}",
        "data=synthetic",  # the hand-made checkpoint records no data
        f"data.root={tiny_dataset}",
        "data.synthetic.preset=tiny",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={out}",
        "save_predictions=true",
        "num_workers=0",
    )
    assert done.returncode == 0, done.stderr
    for name in OUR_FILES:
        assert (out / name).is_file(), name
    num_test = len(parse_split_file(tiny_dataset / "raw" / "splits" / "test_files.txt"))
    assert np.load(out / "disparities.npy").shape == (num_test, *MODEL_SIZE)
    report = json.loads((out / "eval_metrics.json").read_text())
    assert report["info"]["checkpoint"] == str(checkpoint.resolve())
    assert set(report["metrics"]) == {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}
    assert re.search(r"^\| ours +\| MS +\| this run +\|", done.stdout, re.M), done.stdout


@pytest.mark.slow
def test_eval_cli_bad_checkpoint_is_one_line(repo_root: Path, tiny_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    missing = tmp_path / "nope.ckpt"
    done = run_eval(
        repo_root,
        f"ckpt_path={missing}",
        f"data.root={tiny_dataset}",
        "data.synthetic.preset=tiny",
        f"hydra.run.dir={out}",
    )
    assert done.returncode == 1
    assert done.stderr.strip() == f"error: {missing}: checkpoint not found"
    assert not any((out / name).exists() for name in OUR_FILES)


# eval.py for each protocol: with the real-KITTI data configs (data=kitti_stereo / kitti_odometry pointed at
# the synthetic world's KITTI 2015 and odometry trees, as a user's KITTI copy would be) and with
# data=synthetic, which switches to the protocol's part of the world. Every run starts at once.
PROTOCOL_RUNS = {
    "kitti_stereo/kitti": ("eval=kitti_stereo", "data=kitti_stereo", "data.root={root}/kitti_stereo",
                           "split={root}/kitti_stereo/test_files.txt"),
    "kitti_stereo/synthetic": ("eval=kitti_stereo", "data=synthetic", "data.root={root}",
                               "data.synthetic.preset=tiny"),
    # 4-frame snippets from a 3-frame PoseNet: chained, so they follow from the written trajectory.
    "odometry/kitti": ("eval=odometry", "eval.snippet_length=4", "data=kitti_odometry",
                       "data.root={root}/odometry", "split={root}/odometry/test_files_09.txt"),
    "odometry/synthetic": ("eval=odometry", "eval.snippet_length=4", "data=synthetic", "data.root={root}",
                           "data.synthetic.preset=tiny"),
}  # fmt: skip


@pytest.fixture(scope="module")
def pose_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ``d_dis_p`` checkpoint (random weights) at the model size, 3-frame snippets."""
    from undemon.model import UnDEMoN

    torch.manual_seed(1)
    model = UnDEMoN(model=model_dict("d_dis_p"), height=MODEL_SIZE[0], width=MODEL_SIZE[1], num_frames=3)
    path = tmp_path_factory.mktemp("ckpt") / "d_dis_p.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, path)
    return path


@pytest.fixture(scope="module")
def protocol_runs(
    repo_root: Path, tiny_dataset: Path, pose_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, tuple[Path, int, str]]:
    """``{name: (output dir, exit status, output)}`` of the ``eval.py`` runs of :data:`PROTOCOL_RUNS`."""
    base = tmp_path_factory.mktemp("eval_protocols")
    procs = {}
    for name, overrides in PROTOCOL_RUNS.items():
        out = base / name.replace("/", "_")
        cmd = [
            sys.executable,
            str(repo_root / "eval.py"),
            f"ckpt_path={pose_checkpoint}",
            *(o.format(root=tiny_dataset) for o in overrides),
            f"paths.data_dir={base / 'data'}",
            f"hydra.run.dir={out}",
            "save_predictions=true",
            "num_workers=0",
        ]
        log = base / f"{out.name}.log"
        with log.open("wb") as handle:
            procs[name] = (out, log, subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, cwd=base))
    results = {}
    for name, (out, log, proc) in procs.items():
        proc.wait(timeout=600)
        results[name] = (out, proc.returncode, log.read_text())
    return results


def _d1_all(gt_px: np.ndarray, pred_px: np.ndarray) -> float:
    """MD1's D1-all of one image (evaluation protocol §2), written out here independently."""
    valid = gt_px > 0
    error = np.abs(gt_px - pred_px)
    bad = valid & (error >= 3) & (error >= 0.05 * gt_px)
    return 100.0 * bad.sum() / valid.sum()


def _ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray, align: bool) -> float:
    """SfMLearner's compute_ate (evaluation protocol §3.2): first points aligned, least-squares scale
    (or none), sqrt of the summed squared error divided by n."""
    pred = pred_xyz + (gt_xyz[0] - pred_xyz[0])
    scale = (gt_xyz * pred).sum() / (pred**2).sum() if align else 1.0
    return float(np.sqrt(((scale * pred - gt_xyz) ** 2).sum()) / len(gt_xyz))


@pytest.mark.slow
@pytest.mark.parametrize("config", ["kitti", "synthetic"])
def test_eval_cli_kitti_stereo(
    protocol_runs: dict[str, tuple[Path, int, str]], tiny_dataset: Path, config: str
) -> None:
    out, status, log = protocol_runs[f"kitti_stereo/{config}"]
    assert status == 0, log[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    root = tiny_dataset / "kitti_stereo"
    assert report["protocol"] == "kitti_stereo" and report["data_root"] == str(root.resolve())
    assert report["split_file"] == str((root / "test_files.txt").resolve())
    assert report["counts"] == {"num_images": 3, "num_skipped": 0}
    assert report["settings"]["stereo_baseline"] == 0.54 and report["settings"]["max_depth"] == 80.0
    # D1-all recomputed from the saved predictions against the non-occluded GT (disp_noc_0).
    disparities = np.load(out / "disparities.npy")
    assert disparities.shape == (3, *MODEL_SIZE)
    with open(out / "per_image.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["image"] for r in rows] == ["000000_10", "000001_10", "000002_10"]
    expected = []
    for i, row in enumerate(rows):
        gt = (
            np.asarray(Image.open(root / "training" / "disp_noc_0" / f"{row['image']}.png"), dtype=np.float64)
            / 256
        )
        pred = F.interpolate(torch.from_numpy(disparities[i])[None, None], size=gt.shape, mode="bilinear",
                             align_corners=False)[0, 0].double().numpy() * gt.shape[1]  # fmt: skip
        expected.append(_d1_all(gt, pred))
        assert float(row["d1_all"]) == pytest.approx(expected[-1], abs=1e-6)
    assert report["metrics"]["d1_all"] == pytest.approx(np.mean(expected), abs=1e-6)
    assert 0 < report["metrics"]["d1_all"] <= 100  # random weights: mostly wrong, not all
    assert set(report["metrics"]) == {"d1_all", "abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}
    table = (out / "metrics.md").read_text()
    assert "GT disp_noc_0, depth 0.001-80 m, baseline 0.54 m, no crop" in table.splitlines()[0]
    assert "Published rows: UnDEMoN 2.0 Table 2" in table and "| Monodepth " in table


@pytest.mark.slow
@pytest.mark.parametrize("config", ["kitti", "synthetic"])
def test_eval_cli_odometry(
    protocol_runs: dict[str, tuple[Path, int, str]], tiny_dataset: Path, config: str
) -> None:
    from undemon.kitti.files import read_poses

    out, status, log = protocol_runs[f"odometry/{config}"]
    assert status == 0, log[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    root = tiny_dataset / "odometry"
    assert report["protocol"] == "odometry" and report["settings"]["snippet_length"] == 4
    poses = read_poses(root / "poses" / "09.txt")  # 5 frames: the 4 listed pairs reach frame 4
    assert report["counts"]["num_images"] == len(poses) - 4 + 1
    # The GT trajectory written is poses/09.txt in its first frame; the prediction is chained.
    gt = np.asarray(read_poses(out / "trajectory_09_gt.kitti.txt"))
    np.testing.assert_allclose(gt, np.linalg.solve(poses[0], poses), atol=1e-9)
    pred = np.asarray(read_poses(out / "trajectory_09_pred.kitti.txt"))
    assert pred.shape == gt.shape and np.allclose(pred[0], np.eye(4))
    with open(out / "per_snippet.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["sequence"], int(r["start_frame"])) for r in rows] == [("09", 0), ("09", 1)]
    for row in rows:
        s = int(row["start_frame"])
        g = np.linalg.solve(gt[s], gt[s : s + 4])[:, :3, 3]
        p = np.linalg.solve(pred[s], pred[s : s + 4])[:, :3, 3]
        assert float(row["ate_aligned"]) == pytest.approx(_ate(g, p, align=True), rel=1e-5)
        assert float(row["ate_metric"]) == pytest.approx(_ate(g, p, align=False), rel=1e-5)
    assert report["metrics"]["ate_metric"] == pytest.approx(np.mean([float(r["ate_metric"]) for r in rows]))
    assert report["metrics"]["ate_metric"] > 0 and report["metrics"]["re"] > 0
    for name in ("trajectory_09_pred.tum.txt", "trajectory_09_gt.tum.txt", "trajectory_09.png", "metrics.md"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_eval_cli_refuses_a_protocol_for_other_data(
    repo_root: Path, tiny_dataset: Path, pose_checkpoint: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    done = run_eval(
        repo_root,
        f"ckpt_path={pose_checkpoint}",
        "data=kitti_stereo",
        f"data.root={tiny_dataset / 'kitti_stereo'}",
        "eval=odometry",
        f"hydra.run.dir={out}",
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip() == (
        "error: config key 'data.dataset._target_': eval.protocol=odometry reads KittiOdometryDataset data, "
        "but data.dataset is KittiStereo2015Dataset (eval=kitti_stereo evaluates that)"
    )
    assert "Traceback" not in done.stdout + done.stderr
    assert not any((out / name).exists() for name in (*OUR_FILES, "per_snippet.csv"))


def test_bad_checkpoint_writes_nothing(tiny_dataset: Path, tmp_path: Path) -> None:
    config = {
        "ckpt_path": str(tmp_path / "nope.ckpt"),
        "data": {
            "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset"},
            "root": str(tiny_dataset),
            "synthetic": {"preset": "tiny", "seed": 0},
        },
        "eval": {"protocol": "eigen"},
        "gt_cache_dir": str(tmp_path / "cache"),
    }
    with pytest.raises(DataError, match=r"nope\.ckpt: checkpoint not found"):
        run_from_config(config, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_unreadable_or_poseless_checkpoints_are_data_errors(checkpoint: Path, tmp_path: Path) -> None:
    from undemon.checkpoint import build_nets

    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"\x00not a checkpoint at all" * 8)  # torch.load raises KeyError on these bytes
    with pytest.raises(DataError, match=r"garbage\.ckpt: not a readable PyTorch checkpoint"):
        build_nets(garbage)
    dispnet, posenet, hparams = build_nets(checkpoint)
    assert posenet is None and not dispnet.training and hparams["height"] == MODEL_SIZE[0]
    with pytest.raises(DataError, match=r"last\.ckpt: no 'posenet\.\*' weights"):
        build_nets(checkpoint, need_posenet=True)


def test_unknown_eval_setting_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"eval\.max_dpeth"):
        run_from_config(
            {"ckpt_path": "x", "data": {}, "eval": {"protocol": "eigen", "max_dpeth": 50}}, tmp_path
        )
    with pytest.raises(ConfigError, match=r"'eval\.protocol': expected one of \('eigen', 'kitti_stereo'"):
        run_from_config({"ckpt_path": "x", "data": {}, "eval": {"max_depth": 50}}, tmp_path)
    with pytest.raises(ConfigError, match=r"'eval\.crop'"):
        run_from_config(
            {"ckpt_path": "x", "data": {}, "eval": {"protocol": "kitti_stereo", "crop": "garg"}}, tmp_path
        )


# --------------------------------------------------------------------------------------------------
# Published tables
# --------------------------------------------------------------------------------------------------


def test_published_rows_come_first_and_ours_last() -> None:
    table = comparison_table(
        [{"method": "ours", "abs_rel": 0.5, "a1": 0.25}],
        published=published_rows(EIGEN_TABLES, EigenConfig()),
    )
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()]
    assert rows[0][:5] == ["Method", "Supervision", "Source", "Abs Rel", "Sq Rel"]
    assert rows[2][:4] == ["Train set mean", "D", "published", "0.3610"]
    assert rows[-1] == ["ours", "-", "this run", "0.5000", "-", "-", "-", "0.2500", "-", "-"]
    assert rows[-2][:6] == ["UnDEMoN 2.0", "MS", "published", "0.1277", "1.0125", "5.3490"]


def test_published_tables_by_protocol_settings() -> None:
    assert published_rows(EIGEN_TABLES, EigenConfig(max_depth=50.0))[-1].values["abs_rel"] == 0.121
    # The paper has no rows at another cap, crop, GT source or scaling: none, and the caption says so.
    for other in ({"max_depth": 60.0}, {"crop": "eigen"}, {"gt_source": "dense"}, {"median_scaling": True}):
        assert published_rows(EIGEN_TABLES, EigenConfig(**other)) == (), other
        caption = published_caption(EIGEN_TABLES, EigenConfig(**other))
        assert caption.startswith("Published rows: none at these settings; UnDEMoN 2.0 Table 1"), caption
    assert published_rows(KITTI_STEREO_TABLES, KittiStereoConfig())[0].values["d1_all"] == 30.272
    assert published_rows(KITTI_STEREO_TABLES, KittiStereoConfig(stereo_baseline=None)) == ()
    undemon2 = published_rows(ODOMETRY_TABLES, OdometryConfig())[0]
    assert undemon2.method == "UnDEMoN 2.0" and undemon2.values["07/t_ate"] == 0.0730
    assert published_rows(ODOMETRY_TABLES, OdometryConfig(snippet_length=5)) == ()


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["32-true", "bf16-mixed"])
def test_eval_reproduces_the_training_test_metrics(
    tiny_dataset: Path, checkpoint: Path, tmp_path: Path, precision: str
) -> None:
    """One metric implementation: Lightning's test loop of the model and evaluate() agree, also when the
    trainer runs in bf16 (validation and test always run in float32)."""
    from lightning.pytorch import Trainer

    from undemon.checkpoint import build_nets
    from undemon.data.datamodule import StereoDataModule
    from undemon.model import UnDEMoN

    hparams = torch.load(checkpoint, weights_only=True)["hyper_parameters"]
    model = UnDEMoN(**hparams)
    model.load_state_dict(torch.load(checkpoint, weights_only=True)["state_dict"])
    data = {
        "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset"},
        "root": str(tiny_dataset),
        "synthetic": {"preset": "tiny", "seed": 0},
        "height": MODEL_SIZE[0],
        "width": MODEL_SIZE[1],
        "num_frames": 1,
        "batch_size": 2,
        "num_workers": 0,
    }
    trainer = Trainer(
        accelerator="cpu",
        precision=precision,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.test(model, datamodule=StereoDataModule(data), verbose=False)
    logged = {
        k.removeprefix("test/"): float(v)
        for k, v in trainer.callback_metrics.items()
        if k.startswith("test/")
    }

    dispnet, _, _ = build_nets(checkpoint)
    raw = tiny_dataset / "raw"
    report = evaluate(
        dispnet, raw, raw / "splits" / "test_files.txt", EigenConfig(), tmp_path, size=MODEL_SIZE
    )
    for name, value in report["metrics"].items():
        assert value == pytest.approx(logged[name], rel=1e-5), name
