"""Determinism (issue 7): the same seed on the CPU gives identical weights and metrics; the trainer is
deterministic on the CPU and only warns on GPUs, where grid_sample's backward has no deterministic
kernel."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from train_cli import REPO_ROOT, assert_same_weights, finish, run_dirs, start, train_cmd

import undemon.config  # noqa: F401  (the schemas and the run-dir resolver)
from undemon.geometry import warp_horizontal
from undemon.train import _trainer_kwargs


@pytest.mark.slow
def test_same_seed_twice_gives_identical_weights_and_metrics(tiny_dataset: Path, tmp_path: Path) -> None:
    overrides = [
        f"data.root={tiny_dataset}",
        "seed=11",
        "trainer.max_steps=4",
        "trainer.val_check_interval=2",
        # workers too: their seeds come from the run's seed, and augmentation from its own generator
        "data.num_workers=1",
    ]
    procs = {
        name: start(train_cmd(*overrides, f"paths.log_dir={tmp_path / name}"), tmp_path / f"{name}.log")
        for name in ("first", "second")
    }
    results = {}
    for name, proc in procs.items():
        status, out = finish(proc, tmp_path / f"{name}.log")
        assert status == 0, out[-3000:]
        (run_dir,) = run_dirs(tmp_path / name)
        results[name] = run_dir
    first, second = results["first"], results["second"]
    assert_same_weights(first / "checkpoints" / "last.ckpt", second / "checkpoints" / "last.ckpt")
    metrics = [json.loads((d / "metrics.json").read_text()) for d in (first, second)]
    assert metrics[0]["test"] and metrics[0]["test"] == metrics[1]["test"]
    assert metrics[0]["val"] == metrics[1]["val"]


@pytest.fixture
def trainer_kwargs(tmp_path: Path):
    def _kwargs(*overrides: str) -> dict:
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
            cfg = compose("train", overrides=[f"paths.output_dir={tmp_path}", *overrides])
        return _trainer_kwargs(cfg)

    yield _kwargs
    GlobalHydra.instance().clear()


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["trainer=cpu"], True),
        (["trainer=ddp_cpu"], True),
        (["trainer=default", "trainer.accelerator=cpu"], True),
        (["trainer=gpu"], False),  # set for speed: cuDNN's fastest kernels (GPU runs are not bit-exact)
        (["trainer=ddp"], "warn"),
        (["trainer=default", "trainer.accelerator=gpu"], "warn"),
        (["trainer=gpu", "trainer.deterministic=true"], True),  # asked for explicitly: fails loudly on CUDA
    ],
)
def test_deterministic_is_true_on_cpu_and_warn_or_off_on_gpu(
    trainer_kwargs, overrides: list[str], expected
) -> None:
    assert trainer_kwargs(*overrides)["deterministic"] == expected


def test_warp_backward_is_deterministic_on_cpu() -> None:
    # The CPU kernels of grid_sample's backward are deterministic: enforcing determinism is safe here.
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        grads = []
        for _ in range(2):
            torch.manual_seed(0)
            img = torch.rand(2, 3, 16, 32, requires_grad=True)
            disp = torch.rand(2, 1, 16, 32) * 0.1
            warp_horizontal(img, disp).square().sum().backward()
            grads.append(img.grad)
        assert torch.equal(grads[0], grads[1])
    finally:
        torch.use_deterministic_algorithms(previous)
