"""Bad input: a dataset with one broken file makes ``train.py`` and ``eval.py`` stop with one
``error: <file>: ...`` line and exit status 1, no traceback, and no output file (metrics, checkpoint); so
do a checkpoint of another model or no checkpoint at all (``eval.py``, ``predict.py``), and a calibration
without ``P_rect_02`` (``predict.py calib=``).

Each case breaks a file of the *first line* of a split: the val split for ``train.py`` (read at setup,
or by the validation after the first step, before any checkpoint), the test split for ``eval.py``.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from model_configs import model_dict
from PIL import Image
from torch.utils.data import DataLoader, Dataset
from train_cli import REPO_ROOT, finish, start, train_cmd

from undemon.errors import DataError


class _Frame:
    """Files of the first sample of a split of the synthetic world's KITTI raw tree."""

    def __init__(self, root: Path, split: str) -> None:
        self.split_file = root / "raw" / "splits" / f"{split}_files.txt"
        folder, frame, _side = self.split_file.read_text().splitlines()[0].split()
        self.date_dir = root / "raw" / folder.split("/")[0]
        drive = root / "raw" / folder
        name = f"{int(frame):010d}"
        self.left = drive / "image_02" / "data" / f"{name}.png"
        self.right = drive / "image_03" / "data" / f"{name}.png"
        self.scan = drive / "velodyne_points" / "data" / f"{name}.bin"
        self.calib = self.date_dir / "calib_cam_to_cam.txt"
        self.dense_gt = drive / "proj_depth" / "groundtruth" / "image_02" / f"{name}.png"
        # KITTI 2015: the first image of the stereo test list.
        self.stereo_right = root / "kitti_stereo" / "training" / "image_3" / "000000_10.png"
        self.stereo_gt = root / "kitti_stereo" / "training" / "disp_noc_0" / "000000_10.png"


def _truncate(path: Path, keep: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def corrupt_png(f: _Frame) -> tuple[Path, str]:
    _truncate(f.left, 0.5)  # the header (and so the size) still reads: the decoder must notice
    return f.left, "corrupt or truncated"


def truncated_scan(f: _Frame) -> tuple[Path, str]:
    data = f.scan.read_bytes()
    f.scan.write_bytes(data[: len(data) // 2 + 6])  # no longer whole (x, y, z, r) float32 records
    return f.scan, "truncated"


def calib_without_p_rect_02(f: _Frame) -> tuple[Path, str]:
    lines = [ln for ln in f.calib.read_text().splitlines() if not ln.startswith("P_rect_02")]
    f.calib.write_text("\n".join(lines) + "\n")
    return f.calib, "P_rect_02"


def malformed_split_line(f: _Frame) -> tuple[Path, str]:
    lines = f.split_file.read_text().splitlines()
    f.split_file.write_text("\n".join([lines[0], "this is not a split line", *lines[1:]]) + "\n")
    return f.split_file, ":2:"


def missing_right_image(f: _Frame) -> tuple[Path, str]:
    f.right.unlink()
    return f.right, "image not found"


def wrong_image_size(f: _Frame) -> tuple[Path, str]:
    # A 10x10 image where the calibration (S_rect_02) and the other images say 375x1242-like.
    Image.new("RGB", (10, 10)).save(f.left)
    return f.left, "10x10"


def wrong_size_dense_gt(f: _Frame) -> tuple[Path, str]:
    # eval.gt_source=dense reads the depth PNG at the size it was stored at: a smaller one must not be used.
    Image.fromarray(np.zeros((30, 100), dtype=np.uint16)).save(f.dense_gt)
    return f.dense_gt, "GT map is 30x100"


def missing_stereo_right_image(f: _Frame) -> tuple[Path, str]:
    f.stereo_right.unlink()
    return f.stereo_right, "image not found"


def wrong_size_stereo_gt(f: _Frame) -> tuple[Path, str]:
    Image.fromarray(np.zeros((30, 100), dtype=np.uint16)).save(f.stereo_gt)
    return f.stereo_gt, "GT map is 30x100"


Corruption = Callable[[_Frame], tuple[Path, str]]
TRAIN_CASES: list[Corruption] = [
    corrupt_png,
    truncated_scan,
    calib_without_p_rect_02,
    malformed_split_line,
    missing_right_image,
    wrong_image_size,
]
# eval.py: every case of train.py on the Eigen-like test split (its dataset checks the right views too),
# plus ground truth of the wrong size and the KITTI 2015 protocol's files; each with its eval overrides.
EVAL_CASES: dict[Corruption, tuple[str, ...]] = {
    **{case: () for case in TRAIN_CASES},
    wrong_size_dense_gt: ("eval.gt_source=dense",),
    missing_stereo_right_image: ("eval=kitti_stereo",),
    wrong_size_stereo_gt: ("eval=kitti_stereo",),
}


def _corrupted(tiny_dataset: Path, base: Path, split: str, case: Corruption) -> tuple[Path, Path, str]:
    root = base / case.__name__ / "data"
    shutil.copytree(tiny_dataset, root)
    path, fragment = case(_Frame(root, split))
    return root, path, fragment


def _assert_one_line_error(
    case: str, status: int, out: str, path: Path, fragment: str, outputs: list[Path]
) -> None:
    assert status == 1, f"{case}: {out[-2000:]}"
    assert "Traceback" not in out, f"{case}: {out[-2000:]}"
    errors = [line for line in out.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, f"{case}: {out[-2000:]}"
    assert str(path) in errors[0] and fragment in errors[0], f"{case}: {errors[0]}"
    assert not outputs, f"{case}: output files remain: {outputs}"


@pytest.mark.slow
def test_train_stops_with_one_line_naming_the_file(tiny_dataset: Path, tmp_path: Path) -> None:
    runs = []
    for case in TRAIN_CASES:
        root, path, fragment = _corrupted(tiny_dataset, tmp_path, "val", case)
        log_dir = root.parent / "logs"
        cmd = train_cmd(
            f"data.root={root}",
            f"paths.log_dir={log_dir}",
            "trainer.max_steps=1",
            "trainer.val_check_interval=1",
            # the worker path: torch re-raises a worker's exception in the main process
            *(["data.num_workers=1"] if case is corrupt_png else []),
        )
        # All cases at once: most of each run is start-up.
        runs.append((case, path, fragment, log_dir, start(cmd, root.parent / "train.log")))
    for case, path, fragment, log_dir, proc in runs:
        status, out = finish(proc, log_dir.parent / "train.log")
        outputs = [p for p in log_dir.rglob("*") if p.suffix in (".ckpt", ".json") or "partial" in p.name]
        _assert_one_line_error(case.__name__, status, out, path, fragment, outputs)


def _d_checkpoint(path: Path) -> Path:
    """A ``model=d`` checkpoint at 64x128 in the layout train.py writes (random weights)."""
    from undemon.model import UnDEMoN

    torch.manual_seed(0)
    model = UnDEMoN(model=model_dict("d"), height=64, width=128, num_frames=1)
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, path)
    return path


def bad_checkpoints(base: Path) -> dict[str, tuple[Path, str]]:
    """``{case: (checkpoint, expected message fragment)}``: another model's, and no checkpoint at all."""
    from undemon.nets import PoseNet

    good = torch.load(_d_checkpoint(base / "good.ckpt"), weights_only=True)
    other = base / "other_model.ckpt"  # a PoseNet's weights under DispNet's names
    weights = {f"dispnet.{k}": v for k, v in PoseNet(2, 64, 128).state_dict().items()}
    torch.save({"state_dict": weights, "hyper_parameters": good["hyper_parameters"]}, other)
    not_a_checkpoint = base / "photo.png"
    Image.new("RGB", (32, 16)).save(not_a_checkpoint)
    return {
        "other_model": (other, "'dispnet.*' weights do not fit DispNet: 48 missing"),
        "not_a_checkpoint": (not_a_checkpoint, "not a readable PyTorch checkpoint"),
    }


@pytest.mark.slow
def test_eval_stops_with_one_line_naming_the_file(tiny_dataset: Path, tmp_path: Path) -> None:
    ckpt = _d_checkpoint(tmp_path / "last.ckpt")

    def eval_cmd(checkpoint: Path, root: Path, out_dir: Path, *overrides: str) -> list[str]:
        return [
            sys.executable,
            str(REPO_ROOT / "eval.py"),
            f"ckpt_path={checkpoint}",
            "data=synthetic",  # the checkpoints are hand-made and record no data
            f"data.root={root}",
            "data.synthetic.preset=tiny",
            f"paths.data_dir={out_dir.parent / 'cache'}",
            f"hydra.run.dir={out_dir}",
            "num_workers=0",
            *overrides,
        ]

    runs = []
    for case, overrides in EVAL_CASES.items():
        root, path, fragment = _corrupted(tiny_dataset, tmp_path, "test", case)
        out_dir = root.parent / "eval"
        cmd = eval_cmd(ckpt, root, out_dir, *overrides)
        runs.append((case.__name__, path, fragment, out_dir, start(cmd, root.parent / "eval.log")))
    for name, (checkpoint, fragment) in bad_checkpoints(tmp_path).items():
        out_dir = tmp_path / name / "eval"
        out_dir.parent.mkdir()
        cmd = eval_cmd(checkpoint, tiny_dataset, out_dir)
        runs.append((name, checkpoint, fragment, out_dir, start(cmd, out_dir.parent / "eval.log")))
    for name, path, fragment, out_dir, proc in runs:
        status, out = finish(proc, out_dir.parent / "eval.log")
        outputs = [p for p in out_dir.glob("*") if p.is_file() and p.suffix != ".log"]
        _assert_one_line_error(name, status, out, path, fragment, outputs)


@pytest.mark.slow
def test_predict_stops_with_one_line_naming_the_file(tiny_dataset: Path, tmp_path: Path) -> None:
    """predict.py: a bad checkpoint or calibration stops it (exit 1, one line, nothing predicted); an
    unreadable image is named and skipped, the others written, and the exit status is 1 at the end."""
    frame = _Frame(tiny_dataset, "test")
    good = _d_checkpoint(tmp_path / "good.ckpt")
    images = tmp_path / "images"
    images.mkdir()
    shutil.copy(frame.left, images / "a.png")
    corrupt = images / "b.png"
    corrupt.write_bytes(frame.left.read_bytes()[: frame.left.stat().st_size // 2])
    calib = tmp_path / "calib_cam_to_cam.txt"
    lines = [ln for ln in frame.calib.read_text().splitlines() if not ln.startswith("P_rect_02")]
    calib.write_text("\n".join(lines) + "\n")
    cases = {
        name: (checkpoint, checkpoint, fragment, ())
        for name, (checkpoint, fragment) in bad_checkpoints(tmp_path).items()
    }
    cases["calib_without_p_rect_02"] = (good, calib, "P_rect_02", (f"calib={calib}",))
    cases["corrupt_png"] = (good, corrupt, "corrupt or truncated image", ())
    runs = []
    for name, (checkpoint, path, fragment, extra) in cases.items():
        out_dir = tmp_path / "out" / name
        cmd = [
            sys.executable,
            str(REPO_ROOT / "predict.py"),
            f"ckpt_path={checkpoint}",
            f"input={images}",
            f"output={out_dir}",
            "progress=false",
            *extra,
        ]
        runs.append((name, path, fragment, out_dir, start(cmd, tmp_path / f"{name}.log")))
    for name, path, fragment, out_dir, proc in runs:
        status, out = finish(proc, tmp_path / f"{name}.log")
        assert status == 1 and "Traceback" not in out, f"{name}: {out[-2000:]}"
        errors = [line for line in out.splitlines() if "[ERROR]" in line or "[WARNING]" in line]
        assert len(errors) == 1 and str(path) in errors[0] and fragment in errors[0], f"{name}: {out[-2000:]}"
        written = sorted(p.name for p in out_dir.glob("*.png"))
        # Nothing partial: no temporary file, and the readable image only when the run went on.
        assert not [p for p in out_dir.rglob("*") if "partial" in p.name], name
        assert written == (["a_depth.png", "a_disp.png"] if name == "corrupt_png" else []), name


class _Broken(Dataset):
    def __len__(self) -> int:
        return 1

    def __getitem__(self, index: int) -> None:
        raise DataError("/data/raw/x/image_02/data/0000000001.png", "corrupt or truncated image", line=None)


def test_data_error_from_a_worker_keeps_its_one_line_message() -> None:
    # torch re-raises a worker's exception as type(exc)(formatted traceback): still a DataError, and
    # its message is the worker's one line, so train.py prints "error: <file>: ..." without a traceback.
    with pytest.raises(DataError) as info:
        next(iter(DataLoader(_Broken(), num_workers=1)))
    assert str(info.value) == "/data/raw/x/image_02/data/0000000001.png: corrupt or truncated image"
    assert info.value.path == "/data/raw/x/image_02/data/0000000001.png"


def test_data_error_survives_pickling() -> None:
    import pickle

    error = pickle.loads(pickle.dumps(DataError("/a/splits/val_files.txt", "expected 3 fields", line=2)))
    assert str(error) == "/a/splits/val_files.txt:2: expected 3 fields"
    assert (error.path, error.line, error.reason) == ("/a/splits/val_files.txt", 2, "expected 3 fields")
