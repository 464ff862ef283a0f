"""``StereoDataModule``: the datasets, loaders and on-device augmentation of whatever dataset the data
config names (``data.dataset._target_``, the contract of :mod:`undemon.data.base`).

Roots and splits
----------------
* Without ``synthetic``, ``root`` is the dataset's root (what its class's ``root_layout`` says: e.g. the
  KITTI raw root holding ``<date>/``, a stereo folder with ``left/``, ``right/`` and ``calib.yaml``).
* With ``synthetic: {preset, seed}``, ``root`` is the synthetic world's root; :meth:`prepare_data`
  generates it when missing (the generator caches a complete world) and the dataset reads its
  sub-folder (``synthetic_tree``: ``root/raw``, ``root/kitti_stereo`` or ``root/odometry``).
* Split paths: absolute, ``pkg://<name>`` for a list shipped in ``undemon/kitti/split_lists`` (e.g.
  ``pkg://eigen/test_files.txt``), or relative to the dataset's root. ``None``: the synthetic world's
  list (the class's ``synthetic_splits``) with ``synthetic``, else no such split.

Batches
-------
Loaders yield the sample dict of the data contract collated by :func:`undemon.data.datasets.collate`;
:meth:`StereoDataModule.on_after_batch_transfer` then runs the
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
in the checkpoint; the augmentation generator is exposed through :meth:`StereoDataModule.rng_generators`
for :class:`~undemon.resilience.RNGStateCallback`. A resumed run therefore sees the remaining batches of
the interrupted epoch, augmented as they would have been.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.overrides.distributed import UnrepeatedDistributedSampler
from torch.utils.data import DataLoader

from undemon.config import DataConfig, to_dataclass
from undemon.data.augment import Augmenter
from undemon.data.base import SCORED_GROUND_TRUTH, StereoDataset
from undemon.data.datasets import collate
from undemon.errors import ConfigError
from undemon.kitti.splits import resolve_split_path
from undemon.resilience import ResumableDataLoader, ResumableSampler
from undemon.synth.writer import generate


def dataset_root(cfg: DataConfig) -> Path:
    """The folder the dataset reads: ``root``, or its sub-folder of the synthetic world."""
    root = Path(cfg.root)
    tree = cfg.dataset_class().synthetic_tree
    return root / tree if cfg.synthetic is not None and tree is not None else root


def split_path(cfg: DataConfig, stage: str) -> Path | None:
    """The split file of ``stage`` (``train``/``val``/``test``) for a data config, or ``None`` when the
    stage has none (resolved from the config alone: nothing is read or generated)."""
    value = getattr(cfg, f"{stage}_split")
    if value is None and cfg.synthetic is not None:
        value = cfg.dataset_class().synthetic_splits.get(stage)
    return None if value is None else resolve_split_path(value, dataset_root(cfg))


def prepare_synthetic_world(cfg: DataConfig) -> None:
    """Generate the synthetic world at ``cfg.root`` when ``cfg.synthetic`` is set and the world is not
    complete there yet (:func:`undemon.synth.writer.generate` returns a complete one untouched)."""
    if cfg.synthetic is not None:
        generate(Path(cfg.root), preset=cfg.synthetic.preset, seed=cfg.synthetic.seed)


class StereoDataModule(pl.LightningDataModule):
    """Datasets, loaders and on-device augmentation of the configured dataset (see the module docstring).

    Args:
        config: a :class:`~undemon.config.DataConfig` or the equivalent mapping; validated here.
    """

    def __init__(self, config: DataConfig | Mapping[str, Any]) -> None:
        super().__init__()
        self.config: DataConfig = to_dataclass(config, DataConfig, "data")
        self.config.validate()
        self.augmenter = Augmenter(self.config.augment)
        self.datasets: dict[str, StereoDataset] = {}
        self._aug_generator: torch.Generator | None = None

    # ---- data preparation --------------------------------------------------------------------------

    def prepare_data(self) -> None:
        """Generate the synthetic world when ``synthetic`` is set (no-op if it is complete)."""
        prepare_synthetic_world(self.config)

    @property
    def dataset_root(self) -> Path:
        """The folder the dataset reads (:func:`dataset_root`)."""
        return dataset_root(self.config)

    def split_path(self, stage: str) -> Path | None:
        """The resolved split file of ``stage`` (``train``/``val``/``test``), or ``None`` when it has none."""
        return split_path(self.config, stage)

    def build_dataset(self, stage: str) -> StereoDataset | None:
        """The dataset of ``stage`` (``train``/``val``/``test``), or ``None`` when the stage has no split
        (a training set without one is every sample of a dataset that needs no list)."""
        cfg = self.config
        cls = cfg.dataset_class()
        # The contract's constructor (undemon.data.base); the base class itself declares none.
        build: Callable[..., StereoDataset] = cls
        split = self.split_path(stage)
        if split is None and (stage != "train" or cls.needs_split):
            return None
        dataset = build(
            root=self.dataset_root,
            split_file=split,
            height=cfg.height,
            width=cfg.width,
            num_frames=cfg.test_frames() if stage == "test" else cfg.num_frames,
            with_gt=stage != "train" and bool(cls.ground_truth_kinds & SCORED_GROUND_TRUTH),
            **cfg.dataset_options(),
        )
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
                        f"data.{name}_split",
                        f"{self.config.dataset_class().__name__} needs a {name} split list: set this key",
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
        # An empty list is Lightning's "no validation" (data without a val split).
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
        (pixel-centre convention of :func:`undemon.data.base.resize_intrinsics_pixel_centres`, so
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
    """``3,3`` float32 intrinsics at ``(height, width)`` from :meth:`StereoDataModule.camera_info`."""
    return torch.tensor(
        [
            [info["fx"] * width, 0.0, info["cx"] * width - 0.5],
            [0.0, info["fy"] * height, info["cy"] * height - 0.5],
            [0.0, 0.0, 1.0],
        ],
        dtype=torch.float32,
    )
