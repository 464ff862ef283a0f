"""What makes a training run survive being killed: atomic checkpoints and exact resume.

Lightning restores by itself, from a full checkpoint (``Trainer.fit(ckpt_path=...)``): the weights, every
optimizer and LR-scheduler state, ``global_step``, the epoch, the batch progress inside the epoch, the
callbacks' states (e.g. :class:`~lightning.pytorch.callbacks.ModelCheckpoint`'s best path) and the
datamodule's ``state_dict``. It does **not** restore what this module adds:

* :class:`AtomicCheckpointIO` - Lightning's own save writes through an fsspec transaction whose temporary
  file lives in the system temp dir: the final move is a copy when that is another file system, and
  nothing is fsync'ed, so a job killed at the wrong moment can leave a truncated ``last.ckpt``. This
  plugin writes next to the target, fsyncs and renames, so a reader only ever sees an old or a new
  complete file.
* :class:`RNGStateCallback` - the global random generators (python, numpy, torch CPU and CUDA) and the
  named generators a datamodule or module exposes through ``rng_generators()`` (e.g. the augmentation
  generator), per rank, so the random draws after a resume are those an uninterrupted run would make.
* :class:`ResumableSampler` + :class:`ResumableDataLoader` - the data order and the position inside the
  epoch. Lightning saves and restores the state of a train loader that has ``state_dict`` /
  ``load_state_dict`` (``CombinedLoader._state_dicts``, called from ``_FitLoop.on_save_checkpoint`` and
  loaded in ``_FitLoop.setup_data`` before the loader is iterated); without it a resumed run starts the
  interrupted epoch again from its first batch, in another order.
* :func:`choose_resume_checkpoint` - what a resumed run continues from: ``last.ckpt`` when it is intact
  (every zip entry's CRC, a full training state), else the newest intact checkpoint beside it, else a
  :class:`~undemon.errors.DataError` naming the file: never a traceback from deep inside ``torch.load``,
  never a silent restart from step 0.
"""

from __future__ import annotations

import logging
import os
import random
import zipfile
from collections.abc import Iterator, Mapping, Sized
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
import torch.distributed as dist
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.fabric.utilities.types import _PATH
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader, Dataset, DistributedSampler, SequentialSampler

from undemon.errors import DataError
from undemon.io import atomic_open, remove_stale_temps

log = logging.getLogger(__name__)

__all__ = [
    "AtomicCheckpointIO",
    "RNGStateCallback",
    "ResumableDataLoader",
    "ResumableSampler",
    "atomic_torch_save",
    "checkpoint_problem",
    "choose_resume_checkpoint",
]


# -------------------------------------------------------------------------------- atomic checkpoints
def atomic_torch_save(obj: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save`` that never leaves a partial file at ``path`` (:func:`undemon.io.atomic_open`).

    A killed process (SIGKILL runs no cleanup) can leave a temporary file behind: every save removes
    those of its directory first, which assumes one writer per directory (Lightning saves on global
    rank 0 only, one file after the other).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(target.parent)
    with atomic_open(target) as fh:
        torch.save(obj, fh)


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning ``CheckpointIO`` plugin whose saves are atomic (see :func:`atomic_torch_save`).

    ``Trainer(plugins=[AtomicCheckpointIO()])``; every checkpoint (``last.ckpt``, the best one, periodic
    ones from ``ModelCheckpoint(every_n_train_steps=N)``) then goes through it. The strategy calls it on
    global rank 0 only. Loading is :class:`TorchCheckpointIO`'s. Remote URLs (``s3://`` ...) keep
    Lightning's fsspec save: a rename is not atomic on object stores, which publish a write whole anyway.
    """

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: _PATH, storage_options: Any | None = None
    ) -> None:
        if "://" in str(path):
            super().save_checkpoint(checkpoint, path, storage_options)
            return
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} does not take storage_options (got {storage_options!r})")
        atomic_torch_save(checkpoint, path)


# ----------------------------------------------------------------------------- choosing what to resume
#: What a checkpoint needs for ``Trainer.fit(ckpt_path=...)`` to continue a run (not a weights-only file).
RESUME_KEYS: tuple[str, ...] = ("state_dict", "optimizer_states", "loops", "global_step")


def checkpoint_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be resumed from, or ``None`` when it is an intact full training checkpoint.

    A checkpoint torch wrote is a zip archive with a CRC32 per entry: a file cut short (a machine dying
    mid-copy, a full disk) has no central directory, and a damaged byte fails its entry's CRC. torch's
    own reader checks neither CRC nor completeness before it is deep in the unpickling, hence
    :mod:`zipfile` first (it reads the whole file once), then a memory-mapped weights-only load of the
    structure.
    """
    path = Path(path)
    if not path.is_file():
        return "no such file"
    if path.stat().st_size == 0:
        return "empty file"
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
    except (zipfile.BadZipFile, OSError) as err:
        return f"truncated or not a checkpoint ({err})"
    if damaged is not None:
        return f"corrupt: entry {damaged} fails its CRC check"
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception as err:  # whatever the unpickler meets in a damaged file
        return f"unreadable ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
    if not isinstance(checkpoint, Mapping):
        return f"not a training checkpoint (a {type(checkpoint).__name__})"
    missing = [key for key in RESUME_KEYS if key not in checkpoint]
    if missing:
        return f"not a full training checkpoint (no {', '.join(missing)})"
    return None


def _global_step(path: Path) -> int:
    # mmap: only the small entries are read, not the tensors.
    return int(torch.load(path, map_location="cpu", weights_only=True, mmap=True)["global_step"])


def choose_resume_checkpoint(preferred: str | os.PathLike[str]) -> tuple[Path, list[tuple[Path, str]]]:
    """The checkpoint to continue a run from: ``preferred`` (``<run>/checkpoints/last.ckpt``) when it is
    intact, else the intact ``*.ckpt`` beside it with the highest ``global_step`` (the newer file on a
    tie).

    Returns:
        ``(checkpoint, rejected)``: ``rejected`` lists ``(file, reason)`` for every unusable file that
        was looked at before the choice (empty when ``preferred`` is intact).

    Raises:
        DataError: naming ``preferred`` and why, when no checkpoint of its folder is intact (a run is
            never silently restarted from scratch).
    """
    preferred = Path(preferred)
    problem = checkpoint_problem(preferred)
    if problem is None:
        return preferred, []
    rejected = [(preferred, problem)]
    candidates = []
    for path in sorted(preferred.parent.glob("*.ckpt")):
        if path == preferred:
            continue
        reason = checkpoint_problem(path)
        if reason is None:
            candidates.append((_global_step(path), path.stat().st_mtime, path))
        else:
            rejected.append((path, reason))
    if not candidates:
        others = f"; nor is any other checkpoint in {preferred.parent}" if len(rejected) > 1 else ""
        raise DataError(preferred, f"cannot resume from it: {problem}{others}")
    return max(candidates)[2], rejected


# ------------------------------------------------------------------------------------------ RNG state
def _global_rng_state() -> dict[str, Any]:
    # Only tensors, ints, floats, strings, lists and tuples: Lightning loads checkpoints with
    # torch.load(weights_only=True), which refuses numpy arrays.
    # The legacy numpy generator is the one seed_everything seeds and libraries draw from.
    np_state = np.random.get_state(legacy=True)  # noqa: NPY002
    assert isinstance(np_state, tuple)  # legacy: (name, keys, pos, has_gauss, cached_gaussian)
    name, keys, pos, has_gauss, cached_gaussian = np_state
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": (name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached_gaussian),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_global_rng_state(state: Mapping[str, Any]) -> None:
    random.setstate(state["python"])
    name, keys, pos, has_gauss, cached_gaussian = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached_gaussian))  # noqa: NPY002
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        # A resume on fewer devices restores the first ones; extra devices keep their seeded state.
        for index, cuda_state in enumerate(state["cuda"][: torch.cuda.device_count()]):
            torch.cuda.set_rng_state(cuda_state, index)


def _named_generators(trainer: pl.Trainer) -> dict[str, torch.Generator]:
    """Generators the datamodule and the LightningModule own, by ``<owner>.<name>``.

    An owner opts in with ``rng_generators() -> Mapping[str, torch.Generator]`` (e.g. the augmenter's
    generator); it must return the same generator objects for the whole run, created on first call.
    """
    found: dict[str, torch.Generator] = {}
    # Lightning's data connector sets trainer.datamodule; the Trainer class does not declare it.
    datamodule = getattr(trainer, "datamodule", None)
    for owner_name, owner in (("datamodule", datamodule), ("module", trainer.lightning_module)):
        getter = getattr(owner, "rng_generators", None)
        if callable(getter):
            for name, generator in getter().items():
                found[f"{owner_name}.{name}"] = generator
    return found


class RNGStateCallback(Callback):
    """Checkpoints the random state of every rank, so a resumed run draws the same numbers.

    Saved: python ``random``, numpy's global generator, torch's CPU generator, the CUDA generators (when
    CUDA is in use) and the generators of :func:`_named_generators`. Every rank's state is gathered into
    the one checkpoint rank 0 writes (``state_dict`` runs on every rank, the file is written by rank 0);
    on load each rank takes its own. A checkpoint from a different world size restores rank 0's state
    on every rank, with a warning: the run continues, but not bit-exactly.
    """

    def __init__(self) -> None:
        self._trainer: pl.Trainer | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        self._trainer = trainer

    def _local_state(self) -> dict[str, Any]:
        assert self._trainer is not None, "state_dict() before setup()"
        generators = _named_generators(self._trainer)
        return {
            "global": _global_rng_state(),
            "generators": {name: gen.get_state() for name, gen in generators.items()},
        }

    def state_dict(self) -> dict[str, Any]:
        local = self._local_state()
        if dist.is_available() and dist.is_initialized():
            # Object collectives go through pickle, which works for every state type above (tuples,
            # numpy arrays, CPU byte tensors), with gloo and NCCL alike.
            ranks: list[Any] = [None] * dist.get_world_size()
            dist.all_gather_object(ranks, local)
        else:
            ranks = [local]
        return {"ranks": ranks}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        assert self._trainer is not None, "load_state_dict() before setup()"
        ranks = state_dict["ranks"]
        rank = self._trainer.global_rank
        if len(ranks) != self._trainer.world_size:
            log.warning(
                "the checkpoint holds the RNG state of %d rank(s), this run has %d: every rank continues "
                "from rank 0's state, so the run is not an exact continuation",
                len(ranks),
                self._trainer.world_size,
            )
            rank = 0
        state = ranks[rank]
        _set_global_rng_state(state["global"])
        generators = _named_generators(self._trainer)
        missing = sorted(set(state["generators"]) - set(generators))
        if missing:
            log.warning("the checkpoint has RNG state for %s, which this run does not have", missing)
        for name, gen_state in state["generators"].items():
            if name in generators:
                generators[name].set_state(gen_state)


# ----------------------------------------------------------------------------------- loader position
class ResumableSampler(DistributedSampler):
    """A :class:`~torch.utils.data.DistributedSampler` whose next epoch can start part-way through.

    The order of epoch ``e`` is ``randperm(len, seed + e)`` sharded by rank (``DistributedSampler``'s),
    so it depends only on the seed and the epoch, never on how many epochs this process has run.
    Lightning calls :meth:`set_epoch` at every epoch start, and does not replace it with its own
    sampler under DDP because it is a ``DistributedSampler``. Give it ``num_replicas`` and ``rank``
    explicitly (``trainer.world_size``, ``trainer.global_rank``): it also works without a process group.
    """

    def __init__(
        self,
        dataset: Sized,
        num_replicas: int = 1,
        rank: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        super().__init__(
            dataset,  # type: ignore[arg-type]
            num_replicas=num_replicas,
            rank=rank,
            shuffle=shuffle,
            seed=seed,
            drop_last=drop_last,
        )
        self._skip = 0

    def skip_next(self, num_indices: int) -> None:
        """Leave out the first ``num_indices`` indices of the next iteration only."""
        if not 0 <= num_indices <= self.num_samples:
            raise ValueError(f"can skip 0..{self.num_samples} indices, got {num_indices}")
        self._skip = num_indices

    def __iter__(self) -> Iterator[int]:
        indices = list(super().__iter__())
        skip, self._skip = self._skip, 0
        return iter(indices[skip:])


class ResumableDataLoader(DataLoader):
    """A train :class:`DataLoader` whose position Lightning checkpoints and restores.

    It takes :class:`DataLoader`'s arguments, with a :class:`ResumableSampler` as ``sampler`` and an
    integer ``batch_size`` (both by keyword); without a ``generator`` it makes one from the sampler's
    seed. ``state_dict()`` = ``{"epoch", "batches"}``: the batches this loader has handed out in its
    current epoch. Lightning's train fetcher does not read ahead of the loop for a loader with a length,
    so that count is exactly the batches the loop has received; a checkpoint written during or after
    batch ``i`` says ``i + 1``. ``load_state_dict`` makes the next iteration
    skip those batches in the sampler, so skipped samples are never loaded (by workers either).
    """

    def __init__(
        self,
        dataset: Dataset,
        *,
        sampler: ResumableSampler,
        batch_size: int,
        generator: torch.Generator | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(sampler, SequentialSampler):
            # Lightning's overfit_batches (conf/debug/overfit.yaml) rebuilds the loader with a
            # SequentialSampler: the same in-order, unshuffled samples, as a resumable sampler.
            sampler = ResumableSampler(dataset, shuffle=False)  # type: ignore[arg-type]
        if not isinstance(sampler, ResumableSampler):
            raise TypeError(f"{type(self).__name__} needs a ResumableSampler, got {type(sampler).__name__}")
        if generator is None:
            # Every iterator draws its workers' base seed from `generator`, else from torch's global RNG:
            # the iterator a resumed run creates mid-epoch would then shift the restored global stream.
            generator = torch.Generator().manual_seed(sampler.seed)
        super().__init__(dataset, sampler=sampler, batch_size=batch_size, generator=generator, **kwargs)
        self._epoch = 0
        self._batches = 0
        self._resume_batches = 0

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        # A generator: the body (and so the sampler's permutation) runs at the first next(), which
        # Lightning makes after its set_epoch() call for the epoch.
        sampler = self.sampler
        assert isinstance(sampler, ResumableSampler) and self.batch_size is not None
        start, self._resume_batches = self._resume_batches, 0
        sampler.skip_next(start * self.batch_size)
        self._epoch, self._batches = sampler.epoch, start
        for batch in super().__iter__():
            self._batches += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        return {"epoch": self._epoch, "batches": self._batches}

    def load_state_dict(self, state_dict: Mapping[str, int]) -> None:
        sampler = self.sampler
        assert isinstance(sampler, ResumableSampler)
        epoch, batches = int(state_dict["epoch"]), int(state_dict["batches"])
        if batches >= len(self):
            # Saved after the epoch's last batch: the run continues with the next epoch from its start.
            epoch, batches = epoch + 1, 0
        sampler.set_epoch(epoch)
        self._epoch, self._resume_batches = epoch, batches
