"""Atomic file writes: a reader sees the old file or the new one, never a partial one.

Every writer in undemon goes through here. The recipe is the same for all of them:

1. a temporary file in the target's folder (so the rename never crosses a file system), named
   ``.<target name>.<random>.undemon-partial`` and created with mode ``0o666`` so that the umask applies
   exactly as for a plain ``open()`` (``tempfile.mkstemp`` would make every file ``0600``);
2. the content is written, flushed and ``fsync``-ed;
3. ``os.replace`` puts it over the target, and the folder is ``fsync``-ed so the rename is durable
   (``durable=False`` skips both ``fsync`` calls: for files inside a staging folder that is itself renamed
   into place once complete, where a crash discards the whole folder anyway);
4. on any failure (an exception in the writer, a full disk, a failed rename) the temporary file is
   removed and the target keeps its previous content.

Three ways in, by what the writer needs:

* :func:`atomic_write_bytes` / :func:`atomic_write_text`: the content is already in memory;
* :func:`atomic_open`: the writer takes a binary file handle (``np.save``, ``torch.save``, PIL's
  ``Image.save(handle, format=...)``);
* :func:`atomic_path`: the writer insists on a file name (ONNX / TorchScript exporters). The name ends
  in ``.undemon-partial``, so writers that pick a format from the extension need it explicitly, and
  ``np.save`` (which appends ``.npy``) wants :func:`atomic_open`.

A process killed by SIGKILL runs no cleanup and may leave a temporary file behind; a single writer of a
folder can remove those with :func:`remove_stale_temps` (it must not while another process writes there).

This module only needs the standard library (the table CLI imports it and must start fast: no torch).
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

__all__ = [
    "TMP_SUFFIX",
    "atomic_open",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "remove_stale_temps",
]

#: Temporary files are ``.<target name>.<random hex>`` + this suffix, beside the target.
TMP_SUFFIX = ".undemon-partial"

StrPath = str | os.PathLike[str]


def _fsync_dir(directory: Path) -> None:
    """Make a rename inside ``directory`` durable (the directory entry is data of its own)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # a platform or file system that cannot open folders: the rename is done anyway
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _create_temp(target: Path) -> tuple[Path, int]:
    """A new, empty temporary file beside ``target`` (parents created): ``(path, open fd for writing)``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = target.parent / f".{target.name}.{secrets.token_hex(8)}{TMP_SUFFIX}"
        try:
            # 0o666 so the umask applies, as for a plain open().
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:  # pragma: no cover - 64 random bits
            continue


def _publish(tmp: Path, target: Path, durable: bool) -> None:
    os.replace(tmp, target)
    if durable:
        _fsync_dir(target.parent)


@contextmanager
def atomic_open(path: StrPath, *, durable: bool = True) -> Iterator[BinaryIO]:
    """Binary handle on a temporary file that replaces ``path`` when the ``with`` block ends normally.

    ``with atomic_open(out / "gt.npz") as f: np.savez_compressed(f, data=x)``. If the block raises, the
    temporary file is removed and ``path`` is left as it was.
    """
    target = Path(path)
    tmp, fd = _create_temp(target)
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            if durable:
                os.fsync(handle.fileno())
        _publish(tmp, target, durable)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: StrPath, *, durable: bool = True) -> Iterator[Path]:
    """Name of a temporary file (created empty) that replaces ``path`` when the ``with`` block ends.

    For writers that need a file name: ``with atomic_path(target) as tmp: torch.onnx.export(m, x, tmp)``.
    The file is ``fsync``-ed before the rename. If the block raises, the temporary file is removed and
    ``path`` is left as it was.
    """
    target = Path(path)
    tmp, fd = _create_temp(target)
    os.close(fd)
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _publish(tmp, target, durable)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: StrPath, data: bytes, *, durable: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (parent folders are created)."""
    with atomic_open(path, durable=durable) as handle:
        handle.write(data)


def atomic_write_text(path: StrPath, text: str, encoding: str = "utf-8", *, durable: bool = True) -> None:
    """Write ``text`` to ``path`` atomically, encoded with ``encoding``; newlines are written as given."""
    atomic_write_bytes(path, text.encode(encoding), durable=durable)


def atomic_write_json(path: StrPath, payload: Any, *, durable: bool = True) -> None:
    """Write ``payload`` as indented JSON (with a final newline) to ``path`` atomically."""
    atomic_write_text(path, json.dumps(payload, indent=2) + "\n", durable=durable)


def remove_stale_temps(directory: StrPath) -> list[Path]:
    """Remove the temporary files that killed writes left in ``directory``; returns what was removed.

    Only safe for the single writer of ``directory``: another process's temporary file looks the same.
    """
    removed = []
    for stale in Path(directory).glob(f".*{TMP_SUFFIX}"):
        stale.unlink(missing_ok=True)
        removed.append(stale)
    return removed
