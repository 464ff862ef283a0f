"""Shared fixtures: a tiny synthetic KITTI tree generated once per test session, and the real split
lists from ../shared (tests that use them skip cleanly when that folder is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from undemon.resolvers import register_configs

# What the entry points do before Hydra composes: the schemas and the undemon_* resolvers.
register_configs()

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_SPLITS = REPO_ROOT.parent / "shared" / "kitti_splits"
#: pytest-timeout of a ``slow`` test that sets none itself (other tests: pyproject's ``timeout``, 300 s).
#: The slow tests train and run subprocesses for minutes; a hung one still fails within 15.
SLOW_TEST_TIMEOUT_S = 900


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("slow") is not None and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(SLOW_TEST_TIMEOUT_S))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def shared_splits() -> Path:
    if not SHARED_SPLITS.is_dir():
        pytest.skip("../shared/kitti_splits is not available")
    return SHARED_SPLITS


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of a `tiny` synthetic world (raw + kitti_stereo + odometry), generated once per session.

    Tests must treat it as read-only; copy it (see `tiny_dataset_copy`) before corrupting files.
    """
    from undemon.synth.writer import generate

    root = tmp_path_factory.mktemp("synthetic") / "tiny"
    generate(root, preset="tiny", seed=0)
    return root


@pytest.fixture
def tiny_dataset_copy(tiny_dataset: Path, tmp_path: Path) -> Path:
    """A private, writable copy of the tiny world (for bad-input tests)."""
    import shutil

    dst = tmp_path / "tiny"
    shutil.copytree(tiny_dataset, dst)
    return dst


#: The shipped lists the KITTI-shaped test world covers (a few frames of each).
KITTI_WORLD_SPLITS = (
    "pkg://eigen_full/train_files.txt",
    "pkg://eigen_full/val_files.txt",
    "pkg://eigen/test_files.txt",
    "pkg://odometry/test_files_09.txt",
    "pkg://kitti_stereo/test_files.txt",
)


@pytest.fixture(scope="session")
def kitti_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A KITTI-shaped world (undemon.synth.writer.generate_kitti) covering the first drive of each
    shipped list, 2 frames per drive (the drive's first and last listed frames for raw lists: drive ends),
    3 odometry frames, 2 KITTI 2015 images; native sizes, rendered at 1/5 of them for speed. Read-only."""
    from undemon.synth.planner import KittiWorldSpec
    from undemon.synth.writer import generate_kitti

    root = tmp_path_factory.mktemp("kitti") / "world"
    spec = KittiWorldSpec(splits=KITTI_WORLD_SPLITS, drives=1, frames_per_drive=2, render_scale=0.2)
    generate_kitti(root, spec, workers=1)
    return root
