"""undemon.io: atomic writes (content, umask permissions, failures keep the old file and leave no temp)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from undemon.io import (
    TMP_SUFFIX,
    atomic_open,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    remove_stale_temps,
)


def _write_bytes(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


def _write_open(path: Path, data: bytes) -> None:
    with atomic_open(path) as handle:
        handle.write(data)


def _write_path(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


WRITERS: dict[str, Callable[[Path, bytes], None]] = {
    "bytes": _write_bytes,
    "open": _write_open,
    "path": _write_path,
}


@pytest.fixture
def umask_027() -> Iterator[int]:
    """A umask that differs from the usual 022, restored afterwards."""
    old = os.umask(0o027)
    try:
        yield 0o027
    finally:
        os.umask(old)


@pytest.mark.parametrize("writer", WRITERS)
def test_content_and_parent_folders(tmp_path: Path, writer: str) -> None:
    target = tmp_path / "a" / "b" / "out.bin"
    WRITERS[writer](target, b"first")
    WRITERS[writer](target, b"second\x00\xff")
    assert target.read_bytes() == b"second\x00\xff"
    assert [p.name for p in target.parent.iterdir()] == ["out.bin"]


def test_without_fsync_the_write_is_still_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(os, "fsync", calls.append)
    atomic_write_text(tmp_path / "a.txt", "x", durable=False)
    with atomic_path(tmp_path / "b.bin", durable=False) as tmp:
        tmp.write_bytes(b"y")
    assert (
        calls == [] and (tmp_path / "a.txt").read_text() == "x" and (tmp_path / "b.bin").read_bytes() == b"y"
    )
    atomic_write_text(tmp_path / "a.txt", "z")
    assert len(calls) == 2  # the file, then the folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_text_is_utf8_and_newlines_are_kept(tmp_path: Path) -> None:
    atomic_write_text(tmp_path / "t.md", "δ<1.25\r\nx\n")
    assert (tmp_path / "t.md").read_bytes() == "δ<1.25\r\nx\n".encode()


def test_numpy_through_a_handle(tmp_path: Path) -> None:
    with atomic_open(tmp_path / "x.npy") as handle:
        np.save(handle, np.arange(3, dtype=np.float32))
    np.testing.assert_array_equal(np.load(tmp_path / "x.npy"), [0, 1, 2])


@pytest.mark.parametrize("writer", WRITERS)
def test_permissions_follow_the_umask(tmp_path: Path, umask_027: int, writer: str) -> None:
    target = tmp_path / "out.png"
    WRITERS[writer](target, b"png")
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask_027  # 0o640, not mkstemp's 0o600
    reference = tmp_path / "plain.png"
    reference.write_bytes(b"png")
    assert target.stat().st_mode & 0o777 == reference.stat().st_mode & 0o777


@pytest.mark.parametrize("writer", ["open", "path"])
def test_a_failing_writer_keeps_the_old_file_and_leaves_no_temp(tmp_path: Path, writer: str) -> None:
    target = tmp_path / "metrics.json"
    atomic_write_text(target, "old")

    with pytest.raises(OSError, match="No space left"):
        if writer == "open":
            with atomic_open(target) as handle:
                handle.write(b"half")
                raise OSError("No space left on device")
        else:
            with atomic_path(target) as tmp:
                tmp.write_bytes(b"half")
                raise OSError("No space left on device")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_a_failing_rename_keeps_the_old_file_and_leaves_no_temp(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "table.md"
    atomic_write_text(target, "old")

    def fail(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"]  # the temp file is gone


def test_the_temp_file_sits_beside_the_target(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "model.onnx") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".model.onnx.")
        assert tmp.name.endswith(TMP_SUFFIX)
        assert tmp.is_file()
    assert not tmp.exists() and (tmp_path / "model.onnx").is_file()


def test_remove_stale_temps_only_removes_ours(tmp_path: Path) -> None:
    stale = tmp_path / f".last.ckpt.k1ll3d{TMP_SUFFIX}"
    stale.write_bytes(b"partial")
    unrelated = tmp_path / "notes.tmp"
    unrelated.write_text("not ours")
    assert remove_stale_temps(tmp_path) == [stale]
    assert not stale.exists() and unrelated.exists()


def test_io_does_not_import_torch() -> None:
    code = "import sys, undemon.io, undemon.cli.table; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
