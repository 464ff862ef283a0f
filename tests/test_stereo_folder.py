"""Your own stereo rig: the folder's ground-truth disparity files, the pixel metrics (EPE, bad-k, D1) and
``eval=stereo_folder`` with the ground truth fed back; the composed ``data=stereo_folder`` config."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from oracles import ORACLE, DisparityOracle
from PIL import Image
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_cli import run_script

from undemon.config import EvalRuntimeConfig, SemiglobalConfig, StereoFolderConfig
from undemon.data.stereo_folder import StereoFolderDataset, read_disparity, read_pfm, write_pfm
from undemon.errors import ConfigError, DataError
from undemon.eval.runner import evaluate, run_from_config
from undemon.eval.stereo import DisparityMetrics, d1_all

NATIVE = (24, 40)  # H, W of the images the tests write


def write_rig(
    root: Path, names: tuple[str, ...] = ("a.png", "b.png"), disp: dict[str, np.ndarray] | None = None
) -> Path:
    """A stereo folder of random images of size :data:`NATIVE`; ``disp`` maps file names in ``disp/`` to
    the array written there (by extension: 8-bit PNG, 16-bit PNG if the dtype is uint16, PFM, .npy)."""
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (root / side).mkdir(parents=True)
        for name in names:
            pixels = rng.integers(0, 256, (*NATIVE, 3), dtype=np.uint8)
            Image.fromarray(pixels).save(root / side / name)
    (root / "calib.yaml").write_text("focal: 50.0\nbaseline: 0.1\n")
    if disp:
        (root / "disp").mkdir()
        for name, values in disp.items():
            path = root / "disp" / name
            if name.endswith(".png"):
                Image.fromarray(values).save(path)
            elif name.endswith(".pfm"):
                write_pfm(path, values)
            else:
                np.save(path, values)
    return root


def ramp() -> np.ndarray:
    """A GT disparity in px that varies along both axes (so a flipped or transposed read shows)."""
    ys, xs = np.mgrid[0 : NATIVE[0], 0 : NATIVE[1]]
    return (2.0 + 0.25 * xs + 0.5 * ys).astype(np.float32)


# --------------------------------------------------------------------------------------------------
# disp/ files
# --------------------------------------------------------------------------------------------------


def test_pfm_round_trip_keeps_row_order_and_reads_inf_as_unknown(tmp_path: Path) -> None:
    values = ramp()
    values[3, 5] = np.inf
    write_pfm(tmp_path / "d.pfm", values)
    assert (tmp_path / "d.pfm").read_bytes().startswith(b"Pf\n40 24\n-1.0\n")
    back = read_pfm(tmp_path / "d.pfm")
    np.testing.assert_array_equal(back, values)
    disp = read_disparity(tmp_path / "d.pfm")
    assert disp[3, 5] == 0.0 and disp[0, 0] == 2.0 and disp[-1, -1] == values[-1, -1]
    # A big-endian file (positive scale), as some writers produce.
    big = b"Pf\n2 1\n1.0\n" + np.array([[1.5, 2.5]], dtype=">f4").tobytes()
    (tmp_path / "big.pfm").write_bytes(big)
    np.testing.assert_array_equal(read_disparity(tmp_path / "big.pfm"), [[1.5, 2.5]])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"P6\n2 1\n255\n", "not a PFM file"),
        (b"PF\n1 1\n-1.0\n" + bytes(12), "colour PFM"),
        (b"Pf\n4 4\n-1.0\n" + bytes(8), "truncated"),
    ],
)
def test_bad_pfm_files_are_named(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "x.pfm"
    path.write_bytes(content)
    with pytest.raises(DataError, match=message) as err:
        read_disparity(path)
    assert err.value.path == str(path)


def test_png_and_npy_disparities_are_pixels(tmp_path: Path) -> None:
    eight = np.array([[0, 7], [200, 255]], dtype=np.uint8)
    Image.fromarray(eight).save(tmp_path / "e.png")
    np.testing.assert_array_equal(read_disparity(tmp_path / "e.png"), eight.astype(np.float32))
    sixteen = np.array([[0, 300], [1000, 65535]], dtype=np.uint16)
    Image.fromarray(sixteen).save(tmp_path / "s.png")
    np.testing.assert_array_equal(read_disparity(tmp_path / "s.png"), sixteen.astype(np.float32))
    np.save(tmp_path / "n.npy", np.array([[np.inf, 3.5]], dtype=np.float64))
    np.testing.assert_array_equal(read_disparity(tmp_path / "n.npy"), [[0.0, 3.5]])


def test_bad_disparity_values_and_formats_are_errors(tmp_path: Path) -> None:
    np.save(tmp_path / "nan.npy", np.array([[np.nan, 1.0]]))
    with pytest.raises(DataError, match="NaN"):
        read_disparity(tmp_path / "nan.npy")
    np.save(tmp_path / "neg.npy", np.array([[-1.0, 1.0]]))
    with pytest.raises(DataError, match="negative disparity"):
        read_disparity(tmp_path / "neg.npy")
    np.save(tmp_path / "cube.npy", np.zeros((2, 2, 2)))
    with pytest.raises(DataError, match=r"expected an \(H, W\) numeric array"):
        read_disparity(tmp_path / "cube.npy")
    Image.fromarray(np.zeros((2, 2, 3), dtype=np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(DataError, match="single-channel"):
        read_disparity(tmp_path / "rgb.png")
    (tmp_path / "d.tif").write_bytes(b"")
    with pytest.raises(DataError, match="unsupported disparity file"):
        read_disparity(tmp_path / "d.tif")


# --------------------------------------------------------------------------------------------------
# The dataset with ground truth
# --------------------------------------------------------------------------------------------------


def test_dataset_with_gt_reads_disp_named_like_the_left_image(tmp_path: Path) -> None:
    gt = ramp()
    root = write_rig(tmp_path / "rig", names=("a.jpg", "b.png", "c.png"), disp={"a.pfm": gt, "c.npy": gt * 2})
    dataset = StereoFolderDataset(root, 32, 64, with_gt=True)
    # Without a split list: the pairs that have ground truth, the others counted.
    assert dataset.names == ["a.jpg", "c.png"] and dataset.num_without_gt == 1
    sample = dataset[1]
    assert sample["gt_disp"].shape == NATIVE and sample["gt_disp"].dtype == torch.float32
    torch.testing.assert_close(sample["gt_disp"], torch.from_numpy(gt * 2))
    assert sample["left"].shape == (3, 32, 64)
    # Training samples carry no ground truth.
    assert "gt_disp" not in StereoFolderDataset(root, 32, 64)[0]

    split = root / "test_files.txt"
    split.write_text("b.png\n")
    listed = StereoFolderDataset(root, 32, 64, split_file=split, with_gt=True)
    with pytest.raises(DataError, match=r"ground-truth disparity of b\.png not found") as err:
        listed.check_files()
    assert err.value.path == str(root / "disp" / "b.png")


def test_dataset_gt_errors_name_the_file(tmp_path: Path) -> None:
    root = write_rig(tmp_path / "none", disp=None)
    with pytest.raises(DataError, match="no ground-truth disparity for any of the 2 left images"):
        StereoFolderDataset(root, 32, 64, with_gt=True)

    root = write_rig(tmp_path / "size", disp={"a.npy": np.ones((10, 10), np.float32)})
    with pytest.raises(DataError, match=re.escape("disparity is 10x10 (HxW), expected 24x40")):
        StereoFolderDataset(root, 32, 64, with_gt=True)[0]

    root = write_rig(tmp_path / "two", disp={"a.npy": ramp(), "a.pfm": ramp()})
    with pytest.raises(DataError, match=r"two ground-truth files for a\.png"):
        StereoFolderDataset(root, 32, 64, with_gt=True)


# --------------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------------


def test_disparity_metrics_by_hand() -> None:
    gt = torch.tensor([[10.0, 20.0, 40.0, 100.0, 0.0]])
    errors = torch.tensor([[0.5, 1.0, 2.5, 4.0, 9.0]])  # the last pixel has no GT
    pred_px = gt + errors
    metric = DisparityMetrics(keep_per_image=True)
    # The prediction as a fraction of the width at the GT's own resolution (the resize is then exact).
    metric.update([pred_px[0:1] / 5], [gt])
    result = {k: float(v) for k, v in metric.compute().items()}
    assert result["epe"] == pytest.approx((0.5 + 1.0 + 2.5 + 4.0) / 4)
    # bad-k: error strictly above k px (the 1.0 px error is not bad-1).
    assert result["bad1"] == pytest.approx(50.0)
    assert result["bad2"] == pytest.approx(50.0)
    assert result["bad3"] == pytest.approx(25.0)
    # D1: >= 3 px and >= 5 % — 4 px of 100 (4 %) is not; 2.5 px fails the 3 px test.
    assert result["d1_all"] == pytest.approx(0.0)
    assert result["d1_all"] == d1_all(gt, pred_px)
    assert metric.per_image()[0]["index"] == 0


def test_disparity_metrics_average_images_and_skip_empty_ones() -> None:
    metric = DisparityMetrics()
    gt = torch.full((2, 4), 10.0)
    metric.update([torch.full((1, 2), 11.0 / 4), torch.full((1, 2), 15.0 / 4)], [gt, gt])
    metric.update([torch.full((1, 2), 1.0)], [torch.zeros(2, 4)])
    result = {k: float(v) for k, v in metric.compute().items()}
    assert result["epe"] == pytest.approx(3.0)  # (1 + 5) / 2
    assert result["bad3"] == pytest.approx(50.0) and result["d1_all"] == pytest.approx(50.0)
    assert metric.counts() == {"num_images": 2, "num_skipped": 1}


# --------------------------------------------------------------------------------------------------
# eval=stereo_folder
# --------------------------------------------------------------------------------------------------


def test_gt_fed_back_through_the_stereo_folder_evaluation(tmp_path: Path) -> None:
    gt = ramp()
    gt[0, :4] = 0.0  # unknown
    root = write_rig(
        tmp_path / "rig",
        names=("a.png", "b.png", "c.png"),
        disp={"a.pfm": gt, "c.png": (gt * 2).astype(np.uint8)},
    )
    # At the native size the prediction is the GT itself (px / width).
    truth = [gt, (gt * 2).astype(np.uint8).astype(np.float32)]
    oracle = DisparityOracle(torch.stack([torch.from_numpy(t) / NATIVE[1] for t in truth]))
    out = tmp_path / "out"
    # DispNet's disparity alone: the pipeline from the network's output to the metrics.
    settings = StereoFolderConfig(semiglobal=SemiglobalConfig(enabled=False))
    runtime = EvalRuntimeConfig(backend=ORACLE)
    report = evaluate(oracle, root, None, settings, out, size=NATIVE, runtime=runtime)
    assert report["metrics"]["epe"] == pytest.approx(0.0, abs=1e-5)
    assert report["metrics"]["bad1"] == 0.0 and report["metrics"]["d1_all"] == 0.0
    assert report["counts"] == {"num_images": 2, "num_skipped": 0, "num_without_gt": 1}
    assert report["split_file"] is None and report["num_split_lines"] == 2
    with open(out / "per_image.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["image"] for r in rows] == ["a.png", "c.png"]
    assert set(json.loads((out / "eval_metrics.json").read_text())["metrics"]) == {
        "epe",
        "bad1",
        "bad2",
        "bad3",
        "d1_all",
    }
    table = (out / "metrics.md").read_text()
    assert "2 pairs of" in table and "bad-3px (%)" in table and "EPE (px)" in table
    assert "(GT disp/ in px at native size, DispNet alone, no crop, no scaling)" in table.splitlines()[0]
    assert "Published rows: none for this protocol." in table

    # A prediction 4 px too large everywhere: every valid pixel is bad-3, and D1-bad (GT < 80 px).
    shifted = DisparityOracle(torch.stack([torch.from_numpy(t + 4.0) / NATIVE[1] for t in truth]))
    report = evaluate(shifted, root, None, settings, tmp_path / "o2", size=NATIVE, runtime=runtime)
    assert report["metrics"]["epe"] == pytest.approx(4.0, rel=1e-5)
    assert report["metrics"]["bad3"] == pytest.approx(100.0)
    assert report["metrics"]["d1_all"] == pytest.approx(100.0)


def test_eval_config_for_a_stereo_folder_names_the_key(tmp_path: Path) -> None:
    root = write_rig(tmp_path / "rig", disp={"a.npy": ramp()})
    folder = {"dataset": {"_target_": "undemon.data.stereo_folder.StereoFolderDataset"}, "root": str(root)}
    with pytest.raises(ConfigError, match=r"data\.dataset\._target_.*eval=stereo_folder evaluates that"):
        run_from_config({"ckpt_path": "x", "data": folder, "eval": {"protocol": "eigen"}}, tmp_path / "o")
    synthetic = {
        "dataset": {"_target_": "undemon.data.datasets.KittiRawDataset"},
        "root": str(root),
        "synthetic": {"preset": "tiny", "seed": 0},
    }
    with pytest.raises(ConfigError, match=r"'data'.*synthetic world has none of.*left/, right/ and calib"):
        run_from_config(
            {"ckpt_path": "x", "data": synthetic, "eval": {"protocol": "stereo_folder"}}, tmp_path / "o"
        )
    assert not (tmp_path / "o").exists()


def test_a_missing_folder_names_data_root_and_the_layout(tmp_path: Path) -> None:
    from undemon.config import DataConfig

    folder = {"_target_": "undemon.data.stereo_folder.StereoFolderDataset"}
    config = DataConfig(dataset=folder, root=str(tmp_path / "nope"), num_frames=1)
    with pytest.raises(ConfigError, match=r"'data\.root'.*nope does not exist.*left/, right/ and calib"):
        config.validate()


# --------------------------------------------------------------------------------------------------
# The README's lines, end to end
# --------------------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]


def readme_command(script: str, marker: str) -> list[str]:
    """The README's first ``python <script> ...`` line containing ``marker``, as arguments (comment
    dropped)."""
    for line in (REPO / "README.md").read_text().splitlines():
        if line.startswith(f"python {script} ") and marker in line:
            return line.split("#")[0].split()[2:]
    raise AssertionError(f"README.md has no 'python {script} ... {marker}' line")


def shifted_rig(root: Path, disparity: int = 3, n: int = 3) -> Path:
    """A rig whose right images are the left ones moved by ``disparity`` px, with that as ``disp/`` GT."""
    rng = np.random.default_rng(1)
    for side in ("left", "right", "disp"):
        (root / side).mkdir(parents=True)
    for i in range(n):
        texture = rng.integers(0, 256, (NATIVE[0], NATIVE[1] + disparity, 3), dtype=np.uint8)
        # left[x] = texture[x], right[x] = texture[x + d]: left pixel x is right pixel x - d.
        Image.fromarray(texture[:, : NATIVE[1]]).save(root / "left" / f"{i:06d}.png")
        Image.fromarray(texture[:, disparity:]).save(root / "right" / f"{i:06d}.png")
        Image.fromarray(np.full(NATIVE, disparity, dtype=np.uint8)).save(root / "disp" / f"{i:06d}.png")
    (root / "calib.yaml").write_text("focal: 30.0\nbaseline: 0.2\n")
    return root


@pytest.mark.slow
def test_readme_lines_train_and_evaluate_a_stereo_folder(tmp_path: Path) -> None:
    rig = shifted_rig(tmp_path / "rig")
    run_dir = tmp_path / "run"
    train = [a.replace("DIR", str(rig)) for a in readme_command("train.py", "data=stereo_folder")]
    assert train == ["data=stereo_folder", f"data.root={rig}"]
    # Only the length of the run and where it writes are added to the README line.
    done = run_script(
        "train.py",
        [*train, "trainer.max_steps=2", f"hydra.run.dir={run_dir}", f"paths.log_dir={tmp_path / 'logs'}"],
        tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    last = run_dir / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 2
    assert {k.split(".")[0] for k in ckpt["state_dict"]} == {"dispnet", "disnet"}
    # Nothing validates (no val split), so last.ckpt is the only checkpoint.
    assert [p.name for p in (run_dir / "checkpoints").iterdir()] == ["last.ckpt"]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["test"] == {} and metrics["baseline"] == {} and metrics["steps"] == 2
    assert "no test split" in metrics["not_tested"]
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    assert {"train_images/left", "train_images/right"} <= set(events.Tags()["images"])

    # The checkpoint knows its data (the folder): the README's line names only the protocol.
    evaluate_args = [a.replace("RUN", str(run_dir)) for a in readme_command("eval.py", "eval=stereo_folder")]
    assert evaluate_args == [f"ckpt_path={run_dir}/checkpoints/last.ckpt", "eval=stereo_folder"]
    out = tmp_path / "eval"
    done = run_script("eval.py", [*evaluate_args, f"hydra.run.dir={out}", "num_workers=0"], tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / "eval_metrics.json").read_text())
    assert report["protocol"] == "stereo_folder" and report["counts"]["num_images"] == 3
    assert set(report["metrics"]) == {"epe", "bad1", "bad2", "bad3", "d1_all"}
    assert "bad-3px (%)" in done.stdout


def test_the_semi_global_matching_of_a_pair_recovers_its_disparity(tmp_path: Path) -> None:
    """``eval=stereo_folder``'s default: the pair is matched itself; a useless network (a constant) only
    fills what no view sees. A textured fronto-parallel pair at 6 px comes out at 6 px."""
    h, w, shift = 48, 80, 6
    rng = np.random.default_rng(1)
    coarse = rng.random((h // 4 + 1, (w + shift) // 4 + 1, 3))
    scene = np.asarray(
        Image.fromarray((coarse * 255).astype(np.uint8)).resize((w + shift, h), Image.BILINEAR), np.float32
    )
    scene = np.clip(0.7 * scene + 0.3 * rng.integers(0, 256, scene.shape), 0, 255).astype(np.uint8)
    root = tmp_path / "rig"
    for side, view in (("left", scene[:, :w]), ("right", scene[:, shift:])):
        (root / side).mkdir(parents=True)
        Image.fromarray(view).save(root / side / "a.png")
    (root / "disp").mkdir()
    np.save(root / "disp" / "a.npy", np.full((h, w), float(shift), np.float32))
    (root / "calib.yaml").write_text("focal: 50.0\nbaseline: 0.1\n")
    constant = DisparityOracle(torch.full((1, h, w), 0.01))
    settings = StereoFolderConfig(semiglobal=SemiglobalConfig(scale=1.0, max_disp=0.2))
    runtime = EvalRuntimeConfig(backend=ORACLE)
    report = evaluate(constant, root, None, settings, tmp_path / "out", size=(h, w), runtime=runtime)
    assert report["metrics"]["epe"] < 0.2 and report["metrics"]["bad1"] < 2.0, report["metrics"]
    assert "semi-global matching at 1x native size" in (tmp_path / "out" / "metrics.md").read_text()
    # DispNet's constant alone is 5.2 px off everywhere.
    alone = StereoFolderConfig(semiglobal=SemiglobalConfig(enabled=False))
    constant = DisparityOracle(torch.full((1, h, w), 0.01))
    report = evaluate(constant, root, None, alone, tmp_path / "alone", size=(h, w), runtime=runtime)
    assert report["metrics"]["epe"] == pytest.approx(shift - 0.01 * w, abs=1e-4)
