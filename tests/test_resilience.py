"""undemon.resilience: atomic checkpoint writes and exact resume, on a small self-contained Lightning
module (fast, in-process). The end-to-end versions against ``train.py`` are tests/test_resume.py."""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from torch import nn
from torch.utils.data import Dataset

from undemon.errors import DataError
from undemon.resilience import (
    AtomicCheckpointIO,
    ResumableDataLoader,
    ResumableSampler,
    RNGStateCallback,
    atomic_torch_save,
    checkpoint_problem,
    choose_resume_checkpoint,
)

# ------------------------------------------------------------------------- choosing what to resume


def _training_checkpoint(path: Path, step: int) -> None:
    """A file with what Lightning's resume reads (weights, optimizer and loop states, the step)."""
    weights = {"net.weight": torch.full((64, 64), float(step))}
    state = {"state_dict": weights, "optimizer_states": [{}], "loops": {}, "global_step": step}
    atomic_torch_save(state, path)


def _flip_byte_in_the_weights(path: Path) -> None:
    data = bytearray(path.read_bytes())
    middle = data.index(np.float32(3.0).tobytes() * 64)  # inside the tensor entry, not in a zip header
    data[middle + 1] ^= 0xFF
    path.write_bytes(bytes(data))


def test_an_intact_last_checkpoint_is_taken(tmp_path: Path) -> None:
    _training_checkpoint(tmp_path / "last.ckpt", 3)
    _training_checkpoint(tmp_path / "step_0000002-abs_rel_0.5.ckpt", 2)
    assert checkpoint_problem(tmp_path / "last.ckpt") is None
    assert choose_resume_checkpoint(tmp_path / "last.ckpt") == (tmp_path / "last.ckpt", [])


@pytest.mark.parametrize("damage", ["truncated", "empty", "flipped byte", "garbage", "weights only"])
def test_a_damaged_last_checkpoint_falls_back_to_the_newest_intact_one(tmp_path: Path, damage: str) -> None:
    last = tmp_path / "last.ckpt"
    _training_checkpoint(last, 3)
    _training_checkpoint(tmp_path / "step_0000001-abs_rel_0.7.ckpt", 1)
    _training_checkpoint(tmp_path / "step_0000002-abs_rel_0.5.ckpt", 2)
    (tmp_path / "step_0000004-abs_rel_0.4.ckpt").write_bytes(b"PK\x03\x04 cut short")  # damaged too
    reasons = {
        "truncated": "truncated or not a checkpoint",
        "empty": "empty file",
        "flipped byte": "fails its CRC check",
        "garbage": "truncated or not a checkpoint",
        "weights only": "not a full training checkpoint (no optimizer_states, loops)",
    }
    if damage == "truncated":
        last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    elif damage == "empty":
        last.write_bytes(b"")
    elif damage == "flipped byte":
        _flip_byte_in_the_weights(last)
        # torch itself does not notice: it reads the damaged weights back without complaint.
        assert torch.load(last, weights_only=True)["state_dict"]["net.weight"].ne(3.0).any()
    elif damage == "garbage":
        last.write_text("this is not a checkpoint")
    else:
        torch.save({"state_dict": {"net.weight": torch.zeros(2)}, "global_step": 3}, last)
    assert reasons[damage] in (checkpoint_problem(last) or "")

    chosen, rejected = choose_resume_checkpoint(last)
    assert chosen == tmp_path / "step_0000002-abs_rel_0.5.ckpt"  # the highest step of the intact ones
    assert [path.name for path, _ in rejected] == ["last.ckpt", "step_0000004-abs_rel_0.4.ckpt"]
    assert reasons[damage] in rejected[0][1]


def test_no_intact_checkpoint_is_one_error_naming_the_last_one(tmp_path: Path) -> None:
    last = tmp_path / "last.ckpt"
    _training_checkpoint(last, 3)
    last.write_bytes(last.read_bytes()[:100])
    with pytest.raises(DataError) as info:
        choose_resume_checkpoint(last)
    assert str(info.value).startswith(f"{last}: cannot resume from it: truncated or not a checkpoint")
    assert "\n" not in str(info.value)
    (tmp_path / "best.ckpt").write_bytes(b"")
    with pytest.raises(DataError, match=f"nor is any other checkpoint in {tmp_path}"):
        choose_resume_checkpoint(last)


# --------------------------------------------------------------------------------- atomic writes


def test_atomic_save_failure_keeps_previous_file_and_leaves_no_temp(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "checkpoints" / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint({"step": 1, "w": torch.arange(4.0)}, target)

    def crash_mid_write(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        f.write(b"PK\x03\x04 half a zip archive")  # what a killed torch.save leaves behind
        raise OSError("No space left on device")

    monkeypatch.setattr(torch, "save", crash_mid_write)
    with pytest.raises(OSError, match="No space left"):
        io.save_checkpoint({"step": 2, "w": torch.zeros(4)}, target)
    monkeypatch.undo()

    assert sorted(p.name for p in target.parent.iterdir()) == ["last.ckpt"]
    restored = io.load_checkpoint(target)
    assert restored["step"] == 1 and torch.equal(restored["w"], torch.arange(4.0))


def test_atomic_save_removes_leftovers_of_a_killed_write(tmp_path: Path) -> None:
    # SIGKILL runs no cleanup: the temporary files of killed writes stay until the next save there.
    leftovers = [tmp_path / ".last.ckpt.k1ll3d.undemon-partial", tmp_path / ".best.ckpt.x.undemon-partial"]
    for leftover in leftovers:
        leftover.write_bytes(b"partial")
    unrelated = tmp_path / "notes.tmp"
    unrelated.write_text("not ours")
    atomic_torch_save({"step": 3}, tmp_path / "last.ckpt")
    assert not any(p.exists() for p in leftovers) and unrelated.exists()
    assert torch.load(tmp_path / "last.ckpt")["step"] == 3


def test_atomic_save_creates_files_like_open(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    os.umask(umask)
    atomic_torch_save({"step": 1}, tmp_path / "last.ckpt")
    assert (tmp_path / "last.ckpt").stat().st_mode & 0o777 == 0o666 & ~umask


def test_atomic_checkpoint_io_refuses_storage_options(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="storage_options"):
        AtomicCheckpointIO().save_checkpoint({}, tmp_path / "a.ckpt", storage_options={"x": 1})


# ---------------------------------------------------------------------------------------- sampler


def test_sampler_order_depends_only_on_seed_and_epoch() -> None:
    data = list(range(10))
    a = ResumableSampler(data, seed=3)
    a.set_epoch(0)
    epoch0 = list(a)
    a.set_epoch(1)
    epoch1 = list(a)
    assert sorted(epoch0) == data and epoch0 != epoch1

    fresh = ResumableSampler(data, seed=3)  # a new process, straight into epoch 1
    fresh.set_epoch(1)
    assert list(fresh) == epoch1
    fresh.skip_next(4)
    assert list(fresh) == epoch1[4:]
    assert list(fresh) == epoch1  # the skip applies to one iteration only
    with pytest.raises(ValueError):
        fresh.skip_next(11)


def test_sampler_shards_cover_the_data_once() -> None:
    data = list(range(10))
    shards = [ResumableSampler(data, num_replicas=2, rank=r, seed=0) for r in (0, 1)]
    first, second = (list(s) for s in shards)
    assert len(first) == len(second) == 5 and sorted(first + second) == data


def test_loader_needs_a_resumable_sampler() -> None:
    with pytest.raises(TypeError, match="ResumableSampler"):
        ResumableDataLoader(list(range(4)), batch_size=2, sampler=range(4))  # type: ignore[arg-type]


# ------------------------------------------------------------------- exact resume through Lightning

NUM_SAMPLES = 10
BATCH = 2  # 5 batches per epoch
MAX_STEPS = 12  # 2 epochs and 2 batches


class _Samples(Dataset):
    def __len__(self) -> int:
        return NUM_SAMPLES

    def __getitem__(self, index: int) -> dict[str, Any]:
        g = torch.Generator().manual_seed(index)
        x = torch.randn(4, generator=g)
        return {"x": x, "y": x.sum(0, keepdim=True), "index": index}


class _DataModule(pl.LightningDataModule):
    """Shuffled train data with an own augmentation generator, like undemon's StereoDataModule."""

    def __init__(self, num_workers: int) -> None:
        super().__init__()
        self.num_workers = num_workers
        self._augment: torch.Generator | None = None

    def rng_generators(self) -> dict[str, torch.Generator]:
        if self._augment is None:
            self._augment = torch.Generator().manual_seed(torch.initial_seed() + 1)
        return {"augment": self._augment}

    def train_dataloader(self) -> ResumableDataLoader:
        dataset = _Samples()
        sampler = ResumableSampler(
            dataset, num_replicas=self.trainer.world_size, rank=self.trainer.global_rank, seed=7
        )
        return ResumableDataLoader(
            dataset,
            batch_size=BATCH,
            sampler=sampler,
            drop_last=True,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def on_after_batch_transfer(self, batch: dict[str, Any], dataloader_idx: int) -> dict[str, Any]:
        generator = self.rng_generators()["augment"]
        batch["x"] = batch["x"] + 0.1 * torch.rand(batch["x"].shape, generator=generator)
        return batch


class _Module(pl.LightningModule):
    """Draws from python, numpy and torch's global RNGs every step; Adam + a per-step LR schedule."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Linear(4, 1)
        self.seen: list[list[int]] = []

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        self.seen.append(batch["index"].tolist())
        jitter = random.random() + float(np.random.rand())  # noqa: NPY002
        noisy = batch["x"] + 0.1 * torch.randn_like(batch["x"]) + 0.01 * jitter
        return F.mse_loss(self.net(noisy), batch["y"])

    def configure_optimizers(self) -> Any:
        optimizer = torch.optim.Adam(self.parameters(), lr=0.05)
        scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=3, gamma=0.5)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


class _KillAfter(Callback):
    """Stands in for SIGKILL: the run dies right after the checkpoint of step ``step`` is on disk."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_start(self, trainer: pl.Trainer, *args: Any) -> None:
        if trainer.global_step == self.step:
            raise _Killed


class _Killed(Exception):
    pass


def _fit(
    ckpt_dir: Path, num_workers: int, extra: list[Callback], ckpt_path: str | None = None
) -> tuple[_Module, pl.Trainer]:
    pl.seed_everything(0, workers=True)
    module = _Module()
    trainer = pl.Trainer(
        max_steps=MAX_STEPS,
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        deterministic=True,
        plugins=[AtomicCheckpointIO()],
        callbacks=[
            RNGStateCallback(),
            ModelCheckpoint(dirpath=ckpt_dir, save_last=True, save_top_k=0, every_n_train_steps=1),
            *extra,
        ],
    )
    try:
        trainer.fit(module, datamodule=_DataModule(num_workers), ckpt_path=ckpt_path)
    except _Killed:
        pass
    return module, trainer


_reference: dict[int, _Module] = {}


def _uninterrupted(tmp_path: Path, num_workers: int) -> _Module:
    if num_workers not in _reference:
        _reference[num_workers] = _fit(tmp_path / "reference", num_workers, [])[0]
    return _reference[num_workers]


@pytest.mark.parametrize(
    ("num_workers", "kill_step"),
    [(0, 7), (0, 5), (1, 7)],
    ids=["mid-epoch", "epoch-end", "mid-epoch-worker"],
)
def test_resume_continues_exactly(tmp_path: Path, num_workers: int, kill_step: int) -> None:
    reference = _uninterrupted(tmp_path, num_workers)
    assert len(reference.seen) == MAX_STEPS

    ckpt_dir = tmp_path / "run"
    first, _ = _fit(ckpt_dir, num_workers, [_KillAfter(kill_step)])
    assert first.seen == reference.seen[:kill_step]
    last = ckpt_dir / "last.ckpt"
    assert torch.load(last, weights_only=False)["global_step"] == kill_step

    resumed, trainer = _fit(ckpt_dir, num_workers, [], ckpt_path=str(last))
    assert trainer.global_step == MAX_STEPS
    # exactly the batches the interrupted run had not seen yet, in the same order ...
    assert resumed.seen == reference.seen[kill_step:]
    # ... and bit-identical weights (CPU, deterministic kernels): tolerance 0.
    for (name, a), b in zip(reference.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_rng_state_names_a_generator_this_run_lacks(tmp_path: Path, caplog) -> None:
    ckpt_dir = tmp_path / "run"
    _fit(ckpt_dir, 0, [_KillAfter(3)])
    checkpoint = torch.load(ckpt_dir / "last.ckpt", weights_only=False)
    (state,) = [v for k, v in checkpoint["callbacks"].items() if k.startswith("RNGStateCallback")]
    assert set(state["ranks"][0]["generators"]) == {"datamodule.augment"}
    state["ranks"][0]["generators"]["module.dropout"] = torch.Generator().get_state()
    callback = RNGStateCallback()
    callback.setup(_fit_trainer_stub(), _Module(), "fit")
    with caplog.at_level("WARNING", logger="undemon.resilience"):
        callback.load_state_dict(state)
    assert "module.dropout" in caplog.text


def _fit_trainer_stub() -> pl.Trainer:
    trainer = pl.Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False)
    trainer.strategy.connect(_Module())
    return trainer
