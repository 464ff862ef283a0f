"""Bad input (issue 7): a dataset with one broken file makes ``train.py`` and ``eval.py`` stop with one
``error: <file>: ...`` line and exit status 1, no traceback, and no output file (metrics, checkpoint).

Each case breaks a file of the *first line* of a split: the val split for ``train.py`` (read at setup,
or by the validation after the first step, before any checkpoint), the test split for ``eval.py``.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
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


Corruption = Callable[[_Frame], tuple[Path, str]]
TRAIN_CASES: list[Corruption] = [
    corrupt_png,
    truncated_scan,
    calib_without_p_rect_02,
    malformed_split_line,
    missing_right_image,
    wrong_image_size,
]
# eval.py reads the left images, the LiDAR GT and the calibration of the test split; not the right images.
EVAL_CASES: list[Corruption] = [c for c in TRAIN_CASES if c is not missing_right_image]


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


@pytest.mark.slow
def test_eval_stops_with_one_line_naming_the_file(tiny_dataset: Path, tmp_path: Path) -> None:
    from undemon.model import UnDEMoN

    torch.manual_seed(0)
    model = UnDEMoN(model={"name": "d", "nets": ["dispnet"]}, height=64, width=128, num_frames=1)
    ckpt = tmp_path / "last.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, ckpt)

    runs = []
    for case in EVAL_CASES:
        root, path, fragment = _corrupted(tiny_dataset, tmp_path, "test", case)
        out_dir = root.parent / "eval"
        cmd = [
            sys.executable,
            str(REPO_ROOT / "eval.py"),
            f"ckpt_path={ckpt}",
            "data=synthetic",  # the checkpoint is hand-made and records no data
            f"data.root={root}",
            "data.synthetic.preset=tiny",
            f"paths.data_dir={root.parent / 'cache'}",
            f"hydra.run.dir={out_dir}",
            "eval.num_workers=0",
        ]
        runs.append((case, path, fragment, out_dir, start(cmd, root.parent / "eval.log")))
    for case, path, fragment, out_dir, proc in runs:
        status, out = finish(proc, out_dir.parent / "eval.log")
        outputs = [p for p in out_dir.glob("*") if p.is_file() and p.suffix != ".log"]
        _assert_one_line_error(case.__name__, status, out, path, fragment, outputs)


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
