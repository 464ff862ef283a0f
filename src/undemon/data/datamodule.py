"""``KittiDataModule``: KITTI raw (Eigen), KITTI 2015, odometry or a stereo folder, chosen by config.

Roots and splits
----------------
* Without ``synthetic``, ``root`` is the dataset root of the mode: the KITTI raw root (holding
  ``<date>/``), the KITTI 2015 root (holding ``training/``), the odometry root (holding ``sequences/``
  and ``poses/``) or the stereo folder (see :mod:`undemon.data.stereo_folder`).
* With ``synthetic: {preset, seed}``, ``root`` is the synthetic world's root; :meth:`prepare_data`
  generates it when missing (the generator caches a complete world) and the mode reads
  ``root/raw``, ``root/kitti_stereo`` or ``root/odometry``.
* Split paths: absolute, ``pkg://<name>`` for a list shipped in ``undemon/kitti/split_lists`` (e.g.
  ``pkg://eigen/test_files.txt``), or relative to the mode's dataset root. ``None`` takes the mode's
  default (:func:`default_splits`).

Batches
-------
Loaders yield the sample dict of :class:`undemon.data.datasets.KittiDataset` collated by
:func:`undemon.data.datasets.collate`; :meth:`KittiDataModule.on_after_batch_transfer` then runs the
:class:`~undemon.data.augment.Augmenter` on the device, for training batches only. ``batch_size`` is per
device: under DDP every process loads ``batch_size`` samples (Lightning shards the data with a
``DistributedSampler``), so the effective batch is ``batch_size · devices · nodes``. Val/test images are
sharded without repetition, so metrics reduced over the ranks count every image once.

Reproducibility: the datasets draw no random numbers (augmentation happens after the transfer), the
worker seeds come from a ``torch.Generator`` seeded with ``torch.initial_seed()`` (set by
``seed_everything``), and the augmenter has its own generator seeded with
``torch.initial_seed() + global_rank``. With ``seed_everything(seed, workers=True)`` Lightning also
seeds every worker's ``random``/``numpy``/``torch``.

Resume: the train loader is a :class:`~undemon.resilience.ResumableDataLoader` over a
:class:`~undemon.resilience.ResumableSampler` (epoch ``e`` is shuffled with ``torch.initial_seed() + e``
and sharded by rank, so Lightning keeps it under DDP), whose position inside the epoch Lightning saves
in the checkpoint; the augmentation generator is exposed through :meth:`KittiDataModule.rng_generators`
for :class:`~undemon.resilience.RNGStateCallback`. A resumed run therefore sees the remaining batches of
the interrupted epoch, augmented as they would have been.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.overrides.distributed import UnrepeatedDistributedSampler
from torch.utils.data import DataLoader

from undemon.config import DataConfig, to_dataclass
from undemon.data.augment import Augmenter
from undemon.data.datasets import (
    KittiDataset,
    KittiOdometryDataset,
    KittiRawDataset,
    KittiStereo2015Dataset,
    collate,
)
from undemon.data.stereo_folder import StereoFolderDataset
from undemon.errors import ConfigError
from undemon.kitti.splits import PKG_PREFIX, resolve_split_path
from undemon.resilience import ResumableDataLoader, ResumableSampler
from undemon.synth.planner import SUBTREES
from undemon.synth.writer import generate

#: What :meth:`KittiDataModule.build_dataset` returns: every one has ``__len__`` and ``camera(index)``.
SplitDataset = KittiDataset | StereoFolderDataset


def dataset_root(cfg: DataConfig) -> Path:
    """The folder the mode's dataset reads: ``root``, or its sub-folder of the synthetic world."""
    root = Path(cfg.root)
    return root / SUBTREES[cfg.mode] if cfg.synthetic is not None else root


def split_path(cfg: DataConfig, stage: str) -> Path | None:
    """The split file of ``stage`` (``train``/``val``/``test``) for a data config, or ``None`` when the
    stage has none (resolved from the config alone: nothing is read or generated)."""
    value = getattr(cfg, f"{stage}_split") or default_splits(cfg.mode, cfg.synthetic is not None)[stage]
    return None if value is None else resolve_split_path(value, dataset_root(cfg))


def prepare_synthetic_world(cfg: DataConfig) -> None:
    """Generate the synthetic world at ``cfg.root`` when ``cfg.synthetic`` is set and the world is not
    complete there yet (:func:`undemon.synth.writer.generate` returns a complete one untouched)."""
    if cfg.synthetic is not None:
        generate(Path(cfg.root), preset=cfg.synthetic.preset, seed=cfg.synthetic.seed)


def default_splits(mode: str, synthetic: bool) -> dict[str, str | None]:
    """Default ``train``/``val``/``test`` split lists of a mode.

    Synthetic world: raw ``splits/{train,val,test}_files.txt`` (in ``root/raw``), KITTI 2015
    ``test_files.txt`` for val and test, odometry ``{train,val}_files.txt`` and ``test_files_09.txt``
    (the ``tiny`` preset has no odometry train/val lists). Real KITTI: Eigen (``eigen_full`` train/val,
    ``eigen`` test), ``kitti_stereo/test_files.txt``, odometry sequence 09 for val/test. Stereo
    folder: every frame for training, no val/test. A mode without a default train split needs
    ``train_split`` set to train.
    """
    if mode == "stereo_folder":
        return {"train": None, "val": None, "test": None}
    if synthetic:
        if mode == "raw":
            return {s: f"splits/{s}_files.txt" for s in ("train", "val", "test")}
        if mode == "kitti_stereo":
            return {"train": None, "val": "test_files.txt", "test": "test_files.txt"}
        return {"train": "train_files.txt", "val": "val_files.txt", "test": "test_files_09.txt"}
    if mode == "raw":
        return {
            "train": f"{PKG_PREFIX}eigen_full/train_files.txt",
            "val": f"{PKG_PREFIX}eigen_full/val_files.txt",
            "test": f"{PKG_PREFIX}eigen/test_files.txt",
        }
    if mode == "kitti_stereo":
        test = f"{PKG_PREFIX}kitti_stereo/test_files.txt"
        return {"train": None, "val": test, "test": test}
    test = f"{PKG_PREFIX}odometry/test_files_09.txt"
    return {"train": None, "val": test, "test": test}


class KittiDataModule(pl.LightningDataModule):
    """Datasets, loaders and on-device augmentation for every data mode (see the module docstring).

    Args:
        config: a :class:`~undemon.config.DataConfig` or the equivalent mapping; validated here.
    """

    def __init__(self, config: DataConfig | Mapping[str, Any]) -> None:
        super().__init__()
        self.config: DataConfig = to_dataclass(config, DataConfig, "data")
        self.config.validate()
        self.augmenter = Augmenter(self.config.augment)
        self.datasets: dict[str, SplitDataset] = {}
        self._aug_generator: torch.Generator | None = None

    # ---- data preparation --------------------------------------------------------------------------

    def prepare_data(self) -> None:
        """Generate the synthetic world when ``synthetic`` is set (no-op if it is complete)."""
        prepare_synthetic_world(self.config)

    @property
    def dataset_root(self) -> Path:
        """The folder the mode's dataset reads (:func:`dataset_root`)."""
        return dataset_root(self.config)

    def split_path(self, stage: str) -> Path | None:
        """The resolved split file of ``stage`` (``train``/``val``/``test``), or ``None`` when it has none."""
        return split_path(self.config, stage)

    def build_dataset(self, stage: str) -> SplitDataset | None:
        """The dataset of ``stage`` (``train``/``val``/``test``), or ``None`` when the stage has no split."""
        cfg = self.config
        split = self.split_path(stage)
        if stage == "test":
            num_frames = cfg.test_num_frames or (cfg.num_frames if cfg.mode == "odometry" else 1)
        else:
            num_frames = cfg.num_frames
        if cfg.mode == "stereo_folder":
            if split is None and stage != "train":
                return None
            return StereoFolderDataset(self.dataset_root, cfg.height, cfg.width, num_frames, split)
        if split is None:
            return None
        common: dict[str, Any] = {
            "root": self.dataset_root,
            "split_file": split,
            "height": cfg.height,
            "width": cfg.width,
            "num_frames": num_frames,
            "image_ext": cfg.image_ext,
            "with_gt": stage != "train",
            "cache_mb": cfg.cache_mb,
        }
        dataset: KittiDataset
        if cfg.mode == "raw":
            dataset = KittiRawDataset(**common, gt_source=cfg.gt_source)  # type: ignore[arg-type]
        elif cfg.mode == "kitti_stereo":
            dataset = KittiStereo2015Dataset(**common)
        else:
            dataset = KittiOdometryDataset(**common)
        if cfg.check_files:
            dataset.check_files()
        return dataset

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets a Lightning stage (``fit``/``validate``/``test``/``predict``) needs."""
        if not self.dataset_root.is_dir():
            raise ConfigError("data.root", f"{self.dataset_root} does not exist")
        needed = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for name in needed.get(stage or "", ("train", "val", "test")):
            if name in self.datasets:
                continue
            dataset = self.build_dataset(name)
            if dataset is None:
                # Only validation may be absent (Lightning then skips it); training/testing need a split.
                if name != "val":
                    raise ConfigError(
                        f"data.{name}_split", f"{self.config.mode} mode has no default {name} split"
                    )
                continue
            if name == "train" and len(dataset) < self.config.batch_size:
                raise ConfigError(
                    "data.batch_size",
                    f"{len(dataset)} training samples < batch_size {self.config.batch_size}: with drop_last"
                    " no batch would be trained",
                )
            self.datasets[name] = dataset

    # ---- loaders -----------------------------------------------------------------------------------

    def _loader_kwargs(self) -> dict[str, Any]:
        cfg = self.config
        generator = torch.Generator()
        generator.manual_seed(torch.initial_seed())
        return {
            "batch_size": cfg.batch_size,
            "num_workers": cfg.num_workers,
            "persistent_workers": cfg.num_workers > 0,
            "pin_memory": cfg.pin_memory and torch.cuda.is_available(),
            "collate_fn": collate,
            "generator": generator,
        }

    def _loader(self, name: str) -> DataLoader:
        dataset = self.datasets[name]
        sampler = None
        if self.trainer is not None and self.trainer.world_size > 1:
            # Lightning would shard with a DistributedSampler, which repeats images to even out the
            # ranks, and the metrics would count them twice. Here every image goes to exactly one rank
            # (the ranks may differ by one batch; the metrics are reduced once, at epoch end).
            sampler = UnrepeatedDistributedSampler(
                dataset,
                num_replicas=self.trainer.world_size,
                rank=self.trainer.global_rank,
                shuffle=False,
            )
        return DataLoader(dataset, sampler=sampler, shuffle=False, drop_last=False, **self._loader_kwargs())

    def train_dataloader(self) -> DataLoader:
        if "train" not in self.datasets:
            self.setup("fit")
        dataset = self.datasets["train"]
        world_size, rank = (self.trainer.world_size, self.trainer.global_rank) if self.trainer else (1, 0)
        sampler = ResumableSampler(
            dataset,
            num_replicas=world_size,
            rank=rank,
            shuffle=True,
            seed=torch.initial_seed(),
        )
        return ResumableDataLoader(dataset, sampler=sampler, drop_last=True, **self._loader_kwargs())

    def val_dataloader(self) -> DataLoader | list:
        if "val" not in self.datasets:
            self.setup("validate")
        # An empty list is Lightning's "no validation" (stereo folders have no val split by default).
        return self._loader("val") if "val" in self.datasets else []

    def test_dataloader(self) -> DataLoader:
        if "test" not in self.datasets:
            self.setup("test")
        return self._loader("test")

    # ---- augmentation ------------------------------------------------------------------------------

    def rng_generators(self) -> dict[str, torch.Generator]:
        """The augmentation generator (created on first use, seeded ``torch.initial_seed() + rank``),
        whose state :class:`~undemon.resilience.RNGStateCallback` checkpoints and restores."""
        if self._aug_generator is None:
            rank = self.trainer.global_rank if self.trainer is not None else 0
            self._aug_generator = torch.Generator()
            self._aug_generator.manual_seed(torch.initial_seed() + rank)
        return {"augment": self._aug_generator}

    def augment(self, batch: dict[str, Any]) -> dict[str, Any]:
        """Apply the training augmentation to a batch on its device (own seeded generator)."""
        return self.augmenter(batch, generator=self.rng_generators()["augment"])

    def on_after_batch_transfer(self, batch: dict[str, Any], dataloader_idx: int) -> dict[str, Any]:
        """Augment training batches (after they reach the device); other batches pass unchanged."""
        if self.trainer is not None and self.trainer.training:
            return self.augment(batch)
        return batch

    # ---- camera of the training data -----------------------------------------------------------------

    def camera_info(self) -> dict[str, float]:
        """Normalised intrinsics and baseline of the training data (first training sample).

        Returns ``fx = fx_px/W``, ``fy = fy_px/H``, ``cx = (cx_px + 0.5)/W``, ``cy = (cy_px + 0.5)/H``
        (pixel-centre convention of :func:`undemon.data.datasets.scale_intrinsics`, so
        :func:`intrinsics_from_camera_info` gives the exact K at any size), ``baseline`` (m), and the
        training ``height``/``width``.
        """
        if "train" not in self.datasets:
            self.setup("fit")
        K, _, baseline = self.datasets["train"].camera(0)
        h, w = self.config.height, self.config.width
        return {
            "fx": float(K[0, 0]) / w,
            "fy": float(K[1, 1]) / h,
            "cx": (float(K[0, 2]) + 0.5) / w,
            "cy": (float(K[1, 2]) + 0.5) / h,
            "baseline": float(baseline),
            "height": float(h),
            "width": float(w),
        }


def intrinsics_from_camera_info(info: Mapping[str, float], height: int, width: int) -> torch.Tensor:
    """``3,3`` float32 intrinsics at ``(height, width)`` from :meth:`KittiDataModule.camera_info`."""
    return torch.tensor(
        [
            [info["fx"] * width, 0.0, info["cx"] * width - 0.5],
            [0.0, info["fy"] * height, info["cy"] * height - 0.5],
            [0.0, 0.0, 1.0],
        ],
        dtype=torch.float32,
    )
