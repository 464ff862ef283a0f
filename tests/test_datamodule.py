"""StereoDataModule on the generated tiny world (each of its datasets), stereo folders, config and bad-input
errors."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from lightning.pytorch import seed_everything
from PIL import Image

from undemon.config import DataConfig
from undemon.data.base import dataset_target, resize_intrinsics_pixel_centres
from undemon.data.datamodule import StereoDataModule, intrinsics_from_camera_info
from undemon.data.datasets import (
    KittiOdometryDataset,
    KittiRawDataset,
    KittiStereo2015Dataset,
)
from undemon.data.stereo_folder import StereoFolderDataset
from undemon.errors import ConfigError, DataError
from undemon.kitti.calib import load_raw_calib
from undemon.kitti.files import read_poses
from undemon.kitti.lidar import generate_depth_map
from undemon.kitti.splits import parse_split_file

H, W = 64, 128  # network size (the tiny world's native size is read from its calibration)


def module(
    world: Path, cls: type = KittiRawDataset, options: dict | None = None, **overrides
) -> StereoDataModule:
    """A DataModule on the tiny world at ``world`` (its default splits) reading dataset ``cls`` with
    ``options`` (the raw dataset: dense GT by default); ``overrides`` replace config keys."""
    if options is None:
        options = {"gt_source": "dense"} if cls is KittiRawDataset else {}
    values = {
        "root": str(world),
        "synthetic": {"preset": "tiny", "seed": 0},
        "dataset": {"_target_": dataset_target(cls), **options},
        "height": H,
        "width": W,
        "num_frames": 3,
        "batch_size": 2,
        "num_workers": 0,
        "pin_memory": False,
    }
    values.update(overrides)
    return StereoDataModule(values)


def shapes(batch: dict) -> dict:
    return {
        k: tuple(v.shape) if isinstance(v, torch.Tensor) else [tuple(x.shape) for x in v]
        for k, v in batch.items()
    }


def test_raw_batches_match_the_design(tiny_dataset: Path) -> None:
    dm = module(tiny_dataset)
    dm.prepare_data()  # the world exists: a no-op
    dm.setup("fit")
    train = next(iter(dm.train_dataloader()))
    assert shapes(train) == {
        "left": (2, 3, H, W),
        "right": (2, 3, H, W),
        "sources": (2, 2, 3, H, W),
        "sources_right": (2, 2, 3, H, W),
        "source_valid": (2, 2),
        "K": (2, 3, 3),
        "baseline": (2,),
        "index": (2,),
        "native_size": (2, 2),
        "native_focal": (2,),
    }
    assert train["left"].dtype == torch.float32 and 0 <= train["left"].min() and train["left"].max() <= 1
    assert train["K"].dtype == torch.float32 and train["index"].dtype == torch.int64
    # K = the date's P_rect_02 intrinsics rescaled from the native size to H x W.
    entry = parse_split_file(tiny_dataset / "raw/splits/train_files.txt")[int(train["index"][0])]
    calib = load_raw_calib(tiny_dataset / "raw" / entry.folder.split("/")[0])
    native = calib.image_size
    fx, fy, cx, cy = (
        calib.P_rect_02[0, 0],
        calib.P_rect_02[1, 1],
        calib.P_rect_02[0, 2],
        calib.P_rect_02[1, 2],
    )
    sx, sy = W / native[1], H / native[0]
    expected = [[fx * sx, 0, (cx + 0.5) * sx - 0.5], [0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1]]
    torch.testing.assert_close(train["K"][0], torch.tensor(expected, dtype=torch.float32))
    assert train["baseline"][0].item() == pytest.approx(0.54, abs=1e-6)
    assert train["native_size"][0].tolist() == list(native)

    val = next(iter(dm.val_dataloader()))
    assert [tuple(d.shape) for d in val["gt_depth"]] == [native, native]
    assert val["gt_focal"].shape == (2,) and val["gt_focal"][0].item() == pytest.approx(fx)
    assert all(d.max() > 0 for d in val["gt_depth"])

    dm.setup("test")
    test = next(iter(dm.test_dataloader()))
    assert "sources" not in test and len(test["gt_depth"]) == 2  # depth test: single frames


def test_raw_velodyne_gt(tiny_dataset: Path) -> None:
    dm = module(tiny_dataset, options={"gt_source": "lidar_x"}, num_frames=1)
    dm.setup("validate")
    batch = next(iter(dm.val_dataloader()))
    entry = dm.datasets["val"].entries[int(batch["index"][0])]
    drive = tiny_dataset / "raw" / entry.folder
    # The protocol's LiDAR GT (LiDAR-x depth) of the evaluation code, at native size.
    expected = generate_depth_map(
        drive.parent, drive / "velodyne_points/data" / f"{entry.frame:010d}.bin", cam=2
    )
    torch.testing.assert_close(batch["gt_depth"][0], torch.from_numpy(expected), rtol=0, atol=0)
    assert 0 < (batch["gt_depth"][0] > 0).float().mean() < 1


def test_kitti_stereo(tiny_dataset: Path) -> None:
    dm = module(tiny_dataset, KittiStereo2015Dataset)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    assert batch["left"].shape == (2, 3, H, W) and "sources" not in batch
    native = tuple(batch["native_size"][0].tolist())
    assert [tuple(d.shape) for d in batch["gt_disp"]] == [native, native]
    disp, depth = batch["gt_disp"][0], batch["gt_depth"][0]
    valid = disp > 0
    torch.testing.assert_close(depth[valid], batch["gt_focal"][0] * batch["baseline"][0] / disp[valid])


def test_odometry_gt_poses(tiny_dataset: Path, tmp_path: Path) -> None:
    split = tmp_path / "snippets.txt"
    split.write_text("9 1 l\n9 2 l\n")  # the tiny sequence 09 has at least 4 frames
    dm = module(tiny_dataset, KittiOdometryDataset, test_split=str(split))
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    assert batch["sources"].shape == (2, 2, 3, H, W) and batch["gt_poses"].shape == (2, 2, 4, 4)
    poses = read_poses(tiny_dataset / "odometry/poses/09.txt")
    # Rotation part of T_{1->2} equals the cam-0 one (the cam-0 -> cam-2 offset is a pure translation).
    rel = np.linalg.solve(poses[2], poses[1])
    np.testing.assert_allclose(batch["gt_poses"][0, 1, :3, :3].numpy(), rel[:3, :3], atol=1e-5)


def test_on_after_batch_transfer_augments_training_batches_only(tiny_dataset: Path) -> None:
    dm = module(tiny_dataset, augment={"flip_p": 1.0, "crop_p": 0.0, "color_p": 0.0})
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    dm.trainer = SimpleNamespace(training=False, global_rank=0)
    assert dm.on_after_batch_transfer(batch, 0) is batch
    dm.trainer = SimpleNamespace(training=True, global_rank=0)
    out = dm.on_after_batch_transfer(batch, 0)
    torch.testing.assert_close(out["left"], batch["right"].flip(-1))
    torch.testing.assert_close(out["K"][:, 0, 2], W - 1 - batch["K"][:, 0, 2])


def first_augmented_batch(root: Path, seed: int, **overrides) -> dict:
    seed_everything(seed, verbose=False)
    dm = module(root, **overrides)
    dm.setup("fit")
    return dm.augment(next(iter(dm.train_dataloader())))


def test_seeded_reproducibility(tiny_dataset: Path) -> None:
    a = first_augmented_batch(tiny_dataset, 3)
    b = first_augmented_batch(tiny_dataset, 3)
    c = first_augmented_batch(tiny_dataset, 4)
    for key in ("left", "sources", "K", "index"):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    assert not torch.equal(a["left"], c["left"])


def test_worker_loader_matches_in_process_loader(tiny_dataset: Path) -> None:
    seed_everything(0, verbose=False)
    single = next(iter(module(tiny_dataset, num_workers=0).train_dataloader()))
    seed_everything(0, verbose=False)
    loader = module(tiny_dataset, num_workers=1).train_dataloader()
    assert loader.persistent_workers and loader.drop_last
    worker = next(iter(loader))
    for key in single:
        torch.testing.assert_close(worker[key], single[key], rtol=0, atol=0)


def test_camera_info(tiny_dataset: Path) -> None:
    dm = module(tiny_dataset)
    info = dm.camera_info()
    calib = load_raw_calib(tiny_dataset / "raw/2011_09_26")
    h, w = calib.image_size
    assert info["fx"] == pytest.approx(calib.P_rect_02[0, 0] / w)
    assert info["fy"] == pytest.approx(calib.P_rect_02[1, 1] / h)
    assert info["cx"] == pytest.approx((calib.P_rect_02[0, 2] + 0.5) / w)
    assert info["baseline"] == pytest.approx(0.54, abs=1e-6) and (info["height"], info["width"]) == (H, W)
    expected = resize_intrinsics_pixel_centres(calib.K, (h, w), (128, 256))
    torch.testing.assert_close(
        intrinsics_from_camera_info(info, 128, 256), torch.tensor(expected, dtype=torch.float32)
    )


# --------------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------------


def first_train_image(root: Path, cam: int = 2) -> Path:
    entry = parse_split_file(root / "raw/splits/train_files.txt")[0]
    return root / "raw" / entry.folder / f"image_0{cam}" / "data" / f"{entry.frame:010d}.png"


def test_missing_image_fails_at_setup(tiny_dataset_copy: Path) -> None:
    missing = first_train_image(tiny_dataset_copy, cam=3)
    missing.unlink()
    with pytest.raises(DataError, match=r"image not found .*listed in .*train_files.txt:1") as err:
        module(tiny_dataset_copy).setup("fit")
    assert err.value.path == str(missing)


def test_corrupt_png_names_the_file(tiny_dataset_copy: Path) -> None:
    bad = first_train_image(tiny_dataset_copy)
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 50)
    dm = module(tiny_dataset_copy, num_frames=1)
    dm.setup("fit")
    with pytest.raises(DataError, match="corrupt or truncated image") as err:
        dm.datasets["train"][0]
    assert err.value.path == str(bad)


def test_truncated_velodyne_scan(tiny_dataset_copy: Path) -> None:
    entry = parse_split_file(tiny_dataset_copy / "raw/splits/val_files.txt")[0]
    scan = tiny_dataset_copy / "raw" / entry.folder / "velodyne_points/data" / f"{entry.frame:010d}.bin"
    scan.write_bytes(scan.read_bytes()[:-6])
    dm = module(tiny_dataset_copy, options={"gt_source": "lidar_x"})
    dm.setup("validate")
    with pytest.raises(DataError, match="not a multiple of 16") as err:
        dm.datasets["val"][0]
    assert err.value.path == str(scan)


def test_calib_without_p_rect_02(tiny_dataset_copy: Path) -> None:
    entry = parse_split_file(tiny_dataset_copy / "raw/splits/train_files.txt")[0]
    calib = tiny_dataset_copy / "raw" / entry.folder.split("/")[0] / "calib_cam_to_cam.txt"
    calib.write_text(
        "".join(line + "\n" for line in calib.read_text().splitlines() if not line.startswith("P_rect_02"))
    )
    with pytest.raises(DataError, match="missing required key 'P_rect_02'") as err:
        module(tiny_dataset_copy).setup("fit")
    assert err.value.path == str(calib)


def test_malformed_split_line(tiny_dataset_copy: Path) -> None:
    split = tiny_dataset_copy / "raw/splits/train_files.txt"
    lines = split.read_text().splitlines()
    lines[2] = lines[2].replace(" l", " left")
    split.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=re.escape(f"{split}:3: expected monodepth2 format")):
        module(tiny_dataset_copy).setup("fit")


def test_drive_ends_are_kept_and_a_missing_neighbour_is_an_error_not_a_skip(
    tiny_dataset_copy: Path, tmp_path: Path
) -> None:
    split = tmp_path / "test.txt"
    split.write_text(
        (tiny_dataset_copy / "raw/splits/test_files.txt").read_text()
    )  # frames 0..3 of one drive
    dm = module(tiny_dataset_copy, test_split=str(split), test_num_frames=3)
    dm.setup("test")
    test = dm.datasets["test"]
    # Frame 0 has no t-1 and frame 3 no t+1: both lines stay, the missing neighbour flagged.
    assert len(test) == 4 and test.boundary_samples == 2
    assert test[0]["source_valid"].tolist() == [False, True]
    assert test[3]["source_valid"].tolist() == [True, False]
    # A neighbour inside the drive's range that is not on disk is an error naming the file and line.
    drive = parse_split_file(split)[0].folder
    missing = tiny_dataset_copy / "raw" / drive / "image_02/data/0000000002.png"
    missing.unlink()
    with pytest.raises(DataError, match=re.escape(f"{split}:2: temporal neighbour t+1")) as err:
        module(tiny_dataset_copy, test_split=str(split), test_num_frames=3).setup("test")
    assert str(missing) in str(err.value)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"height": 100}, "data.height"),
        ({"width": 0}, "data.width"),
        ({"num_frames": 4}, "data.num_frames"),
        ({"num_frames": 5}, "data.num_frames"),
        ({"dataset": {"_target_": "undemon.data.datasets.KittiDataset2"}}, "data.dataset._target_"),
        ({"dataset": {"_target_": "undemon.config.DataConfig"}}, "data.dataset._target_"),
        ({"dataset": {}}, "data.dataset._target_"),
        ({"options": {"gt_source": "lidar"}}, "data.dataset.gt_source"),
        ({"options": {"gt_sorce": "dense"}}, "data.dataset.gt_sorce"),
        ({"options": {"image_ext": "bmp"}}, "data.dataset.image_ext"),
        ({"options": {"cache_mb": "lots"}}, "data.dataset.cache_mb"),
        ({"options": {"height": 64}}, "data.dataset.height"),
        ({"batch_size": 0}, "data.batch_size"),
        ({"root": "/nonexistent/kitti", "synthetic": None}, "data.root"),
        ({"augment": {"gamma": [1.5, 0.5]}}, "data.augment.gamma"),
        ({"augment": {"flipp": 0.5}}, "data.augment.flipp"),
        ({"colour": True}, "data.colour"),
    ],
)
def test_config_errors_name_the_key(tiny_dataset: Path, overrides: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"'{key}'")) as err:
        module(tiny_dataset, **overrides)
    assert "\n" not in str(err.value)


def test_odometry_accepts_longer_snippets_and_batch_larger_than_split_fails(tiny_dataset: Path) -> None:
    odometry = {"_target_": dataset_target(KittiOdometryDataset)}
    DataConfig(dataset=odometry, root=str(tiny_dataset), num_frames=5, height=64, width=128).validate()
    with pytest.raises(ConfigError, match="training samples < batch_size"):
        module(tiny_dataset, batch_size=64).setup("fit")


def test_synthetic_root_may_be_missing_until_prepare_data(tmp_path: Path) -> None:
    dm = StereoDataModule(
        {
            "dataset": {"_target_": dataset_target(KittiRawDataset)},
            "root": str(tmp_path / "world"),
            "synthetic": {"preset": "tiny"},
            "height": 64,
            "width": 128,
        }
    )
    assert dm.dataset_root == tmp_path / "world" / "raw"
    with pytest.raises(ConfigError, match=re.escape("'data.root'")):
        dm.setup("fit")


# --------------------------------------------------------------------------------------------------
# stereo folder
# --------------------------------------------------------------------------------------------------


def write_stereo_folder(
    root: Path, n: int = 4, calib: str = "focal: 100.0\nbaseline: 0.3\ncx: 50.0\n"
) -> Path:
    for side in ("left", "right"):
        (root / side).mkdir(parents=True)
        for i in range(n):
            pixels = np.random.default_rng(2 * i + (side == "right")).integers(
                0, 256, (48, 104, 3), dtype=np.uint8
            )
            Image.fromarray(pixels).save(root / side / f"{i:04d}.png")
    (root / "calib.yaml").write_text(calib)
    return root


def test_stereo_folder(tmp_path: Path) -> None:
    root = write_stereo_folder(tmp_path / "rig")
    dm = StereoDataModule(
        {
            "root": str(root),
            "dataset": {"_target_": dataset_target(StereoFolderDataset)},
            "height": 32,
            "width": 64,
            "batch_size": 2,
            "num_workers": 0,
        }
    )
    dm.setup("fit")
    assert len(dm.datasets["train"]) == 2  # frames 1, 2: the only ones with t-1 and t+1
    batch = next(iter(dm.train_dataloader()))
    assert batch["sources"].shape == (2, 2, 3, 32, 64)
    sx, sy = 64 / 104, 32 / 48
    expected = torch.tensor(
        [[100 * sx, 0, 50.5 * sx - 0.5], [0, 100 * sy, 24 * sy - 0.5], [0, 0, 1]]
    )  # cy = (H-1)/2
    torch.testing.assert_close(batch["K"][0], expected)
    assert batch["baseline"][0].item() == pytest.approx(0.3)
    assert dm.val_dataloader() == []


def test_stereo_folder_errors(tmp_path: Path) -> None:
    root = write_stereo_folder(tmp_path / "a")
    (root / "right" / "0002.png").unlink()
    with pytest.raises(DataError, match=r"right image of .*0002.png not found") as err:
        StereoFolderDataset(root, 32, 64)
    assert err.value.path == str(root / "right" / "0002.png")

    root = write_stereo_folder(tmp_path / "b", calib="focal: 100.0\n")
    with pytest.raises(DataError, match="missing required key 'baseline'"):
        StereoFolderDataset(root, 32, 64)

    root = write_stereo_folder(tmp_path / "c", calib="focal: 100.0\nbaseline: 0.3\nfocus: 3\n")
    with pytest.raises(DataError, match="unknown key 'focus'"):
        StereoFolderDataset(root, 32, 64)

    root = write_stereo_folder(tmp_path / "d")
    (root / "calib.yaml").unlink()
    (root / "calib.txt").write_text("focal: 90\nbaseline: 0.2\n")
    dataset = StereoFolderDataset(root, 32, 64, num_frames=3, split_file=None)
    assert dataset.calib == {"focal": 90.0, "baseline": 0.2}
    split = root / "train_files.txt"
    split.write_text("0001.png\n0000.png\n")
    with pytest.raises(DataError, match=re.escape(f"{split}:2: 0000.png lacks the temporal neighbours")):
        StereoFolderDataset(root, 32, 64, num_frames=3, split_file=split)
    split.write_text("0001.png\nnope.png\n")
    with pytest.raises(DataError, match=re.escape(f"{split}:2: expected the file name")):
        StereoFolderDataset(root, 32, 64, split_file=split)
    shutil.copy(root / "left" / "0000.png", root / "left" / "notes.txt")
    with pytest.raises(DataError, match="not an image"):
        StereoFolderDataset(root, 32, 64)


def test_trainer_augments_training_batches_only(tiny_dataset: Path) -> None:
    import lightning.pytorch as pl

    class Probe(pl.LightningModule):
        """Records the batches the Trainer hands to the steps (after on_after_batch_transfer)."""

        def __init__(self) -> None:
            super().__init__()
            self.weight = torch.nn.Parameter(torch.zeros(()))
            self.seen: dict[str, dict] = {}

        def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
            self.seen["train"] = batch
            return self.weight * batch["left"].mean()

        def validation_step(self, batch: dict, batch_idx: int) -> None:
            self.seen["val"] = batch

        def configure_optimizers(self) -> torch.optim.Optimizer:
            return torch.optim.SGD(self.parameters(), lr=0.0)

    dm = module(tiny_dataset, augment={"flip_p": 1.0, "crop_p": 0.0, "color_p": 0.0})
    probe = Probe()
    trainer = pl.Trainer(
        max_steps=1,
        limit_val_batches=1,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
    trainer.fit(probe, datamodule=dm)
    trainer.validate(probe, datamodule=dm, verbose=False)
    train, val = probe.seen["train"], probe.seen["val"]
    raw = dm.datasets["train"][int(train["index"][0])]
    torch.testing.assert_close(train["left"][0], raw["right"].flip(-1))  # flipped + swapped
    raw_val = dm.datasets["val"][int(val["index"][0])]
    torch.testing.assert_close(val["left"][0], raw_val["left"])  # untouched
    assert isinstance(val["gt_depth"], list)


def test_image_cache_gives_the_same_samples_and_decodes_each_image_once(
    tiny_dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import undemon.data.datasets as kitti

    split = tiny_dataset / "raw" / "splits" / "train_files.txt"
    args = (tiny_dataset / "raw", split, 64, 128, 3)
    plain, cached = kitti.KittiRawDataset(*args), kitti.KittiRawDataset(*args, cache_mb=64)
    reads: list[Path] = []
    real_read = kitti.decode_rgb
    monkeypatch.setattr(kitti, "decode_rgb", lambda path: reads.append(Path(path)) or real_read(path))
    for _ in range(2):  # the second epoch decodes nothing
        for i in range(len(cached)):
            a, b = plain[i], cached[i]
            for key in ("left", "right", "sources", "sources_right", "K"):
                torch.testing.assert_close(b[key], a[key], rtol=0, atol=0)
    cached_reads = len(reads) - 2 * 6 * len(plain)  # the plain dataset reads 6 images per sample
    assert cached_reads == len(set(reads)) == len(cached._image_cache)


def test_image_cache_evicts_least_recently_used_within_its_limit() -> None:
    from undemon.data.datasets import ImageCache

    cache = ImageCache(limit_mb=3 * 4 / 2**20)  # room for three float32 scalars
    for k in range(4):
        cache.put(Path(str(k)), (1, 1), torch.tensor([float(k)]))
        cache.get(Path("0"))  # keep "0" recently used
    assert cache.get(Path("1")) is None and cache.get(Path("0")) is not None
    assert len(cache) == 3 and cache.bytes == 12
    assert len(ImageCache(0.0)) == 0 and ImageCache(0.0).limit == 0
    with pytest.raises(ValueError, match=">= 0 MB"):
        ImageCache(-1)


def test_negative_cache_size_is_a_config_error(tiny_dataset: Path) -> None:
    raw = {"_target_": dataset_target(KittiRawDataset), "cache_mb": -1.0}
    with pytest.raises(ConfigError, match=r"data\.dataset\.cache_mb"):
        DataConfig(dataset=raw, root=str(tiny_dataset)).validate()
