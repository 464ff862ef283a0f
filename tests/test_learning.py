"""Training teaches depth, from every seed (issues 17, 22): each ablation, trained briefly on the synthetic
world from seeds 0, 1 and 2, predicts the test split clearly better than the train-set-mean baseline; each
ablation overfits one repeated batch (``debug=overfit``) without a non-finite step; and bf16-mixed
training of the default recipe stays finite and lands within a stated tolerance of fp32.

These fail when the losses stop teaching depth (a sign flipped in a warp, a loss term detached, a sampler
misaligned, bf16 losing the gradient), when a seed collapses to an image-independent map (the Xavier
initialisation on an uncentred image did, seed 1: ratio 1.48 for ``d``, ``docs/results.md`` §8.1), and
when a gradient goes NaN on a finite loss (SSIM's backward dividing by its numerator: ``debug=overfit
model=d_dis`` aborted from step 3, §8.2).

The learning runs are the default recipe (``conf/experiment/synthetic.yaml``) at 32x64 instead of its
64x256 (8x cheaper per step) for the first 200 of its 400 steps (``model.optim.total_steps=400``: the
full run's lr schedule), in fp32 so that the result does not depend on the CPU's bf16 support, one thread
each, two at a time. Measured values and the thresholds' margins: ``docs/results.md`` §8.6.

The bf16 comparison runs the recipe itself (64x256, d_dis_p): at 32x64 PoseNet's last convolution sees
a 1x1 map, where oneDNN's bf16 weight gradient comes out non-finite (a torch 2.13 CPU kernel issue,
reproduced on a bare Conv2d), so bf16 training there aborts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_cli import finish, start, train_cmd

from undemon.machine import cpu_precision

pytestmark = pytest.mark.slow

SEED = 0
SEEDS = (0, 1, 2)
MODELS = ("d", "d_dis", "d_dis_p")
SIZE = (32, 64)
STEPS = 200
#: test abs rel / train-set-mean abs rel must be at most this (measured 0.55–0.61 over the nine runs; the
#: old initialisation gave 0.74 / 1.48 / 0.77 for d, seeds 0–2).
RATIO_MAX = 0.75
#: ``debug=overfit``, last / first at most: the repeated batch's training loss (measured 0.30 / 0.29 / 0.31
#: for d / d_dis / d_dis_p) and its val abs rel (step 60 / step 20: 0.73 / 0.74 / 0.84).
OVERFIT_LOSS = 0.5
OVERFIT_DEPTH = 0.95
#: bf16-mixed vs fp32, d_dis_p at the recipe's size after BF16_STEPS steps: |val abs rel difference| /
#: fp32 val abs rel at most this (measured: 0.044, seed 0, the 64x256 recipe; 0.061 at 64x128 before).
BF16_STEPS = 60
BF16_TOLERANCE = 0.20
NATIVE_BF16 = cpu_precision() == "bf16-mixed"


def _overrides(world: Path, run_dir: Path, model: str, precision: str, seed: int) -> list[str]:
    """A learning run: :data:`STEPS` steps of the recipe at :data:`SIZE`."""
    return [
        *_recipe(world, run_dir, model, precision, seed, STEPS),
        f"data.height={SIZE[0]}",
        f"data.width={SIZE[1]}",
    ]


def _recipe(world: Path, run_dir: Path, model: str, precision: str, seed: int, steps: int) -> list[str]:
    """The default recipe's first ``steps`` steps (its lr schedule), validated once at the end."""
    return [
        f"data.root={world}",
        f"hydra.run.dir={run_dir}",
        f"model={model}",
        f"trainer.precision={precision}",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={steps}",
        "model.optim.total_steps=400",
        f"seed={seed}",
        # One thread each: the runs share the cores.
        "num_threads=1",
        "callbacks.image_grids=null",
        "callbacks.progress_bar=null",
        "trainer.enable_progress_bar=false",
    ]


def _overfit(world: Path, run_dir: Path, model: str) -> list[str]:
    """``debug=overfit``: one repeated batch of the recipe, validated on that batch at steps 20, 40, 60."""
    return [
        f"data.root={world}",
        f"hydra.run.dir={run_dir}",
        f"model={model}",
        "debug=overfit",
        "trainer.precision=32-true",
        f"seed={SEED}",
        # The machine's threads, as `python train.py debug=overfit` runs: the NaN of §8.2 showed with two.
        "callbacks.image_grids=null",
        "callbacks.progress_bar=null",
        "trainer.enable_progress_bar=false",
    ]


@pytest.fixture(scope="module")
def learning_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, str]]:
    """``{name: (run directory, console output)}`` of the runs, two at a time: each
    ablation for each of :data:`SEEDS` (``<model>-<seed>``), each ablation overfitting one batch
    (``overfit-<model>``), and ``fp32`` / ``bf16`` (the recipe, where the CPU has native bf16)."""
    from undemon.synth.writer import generate

    base = tmp_path_factory.mktemp("learning")
    world = generate(base / "world", preset="default", seed=0)
    commands = {}
    for model in MODELS:
        for seed in SEEDS:
            commands[f"{model}-{seed}"] = _overrides(world, base / f"{model}-{seed}", model, "32-true", seed)
        commands[f"overfit-{model}"] = _overfit(world, base / f"overfit-{model}", model)
    if NATIVE_BF16:
        for name, precision in (("fp32", "32-true"), ("bf16", "bf16-mixed")):
            commands[name] = _recipe(world, base / name, "d_dis_p", precision, SEED, BF16_STEPS)
    results, pending, running = {}, list(commands.items()), {}
    while pending or running:
        while pending and len(running) < 2:
            name, cmd = pending.pop(0)
            running[name] = start(train_cmd(*cmd, fast=False), base / f"{name}.log")
        name = next(iter(running))
        status, out = finish(running.pop(name), base / f"{name}.log")
        assert status == 0, f"{name}: {out[-3000:]}"
        results[name] = (base / name, out)
    return results


def _metrics(run: tuple[Path, str]) -> dict:
    return json.loads((run[0] / "metrics.json").read_text())


@pytest.mark.timeout(3600)
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("model", MODELS)
def test_training_beats_the_train_set_mean(
    learning_runs: dict[str, tuple[Path, str]], model: str, seed: int
) -> None:
    result = _metrics(learning_runs[f"{model}-{seed}"])
    assert result["steps"] == STEPS and result["model"] == model
    test, baseline = result["test"], result["baseline"]
    ratio = test["abs_rel"] / baseline["abs_rel"]
    assert ratio <= RATIO_MAX, (
        f"{model}, seed {seed}: abs rel {test['abs_rel']:.4f} vs train-set mean {baseline['abs_rel']:.4f}"
    )
    # Not only on average: more pixels within 25 % of the true depth than with the baseline.
    assert test["a1"] > baseline["a1"], (test, baseline)


@pytest.mark.timeout(3600)
@pytest.mark.parametrize("model", MODELS)
def test_each_model_overfits_one_batch(learning_runs: dict[str, tuple[Path, str]], model: str) -> None:
    run_dir, out = learning_runs[f"overfit-{model}"]
    assert "non-finite training loss" not in out, out[-3000:]
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    loss = [e.value for e in events.Scalars("train/total")]
    assert len(loss) == 60, len(loss)
    # The batch is learnt, not only survived: its loss falls to OVERFIT_LOSS of the first step's, and its
    # depth improves from the first validation (step 20) to the last (step 60).
    assert loss[-1] <= OVERFIT_LOSS * loss[0], (loss[0], loss[-1])
    curve = {e.step: e.value for e in events.Scalars("val/abs_rel")}
    steps = sorted(curve)
    assert len(steps) == 3, curve
    assert curve[steps[-1]] <= OVERFIT_DEPTH * curve[steps[0]], curve


@pytest.mark.timeout(1800)
@pytest.mark.skipif(
    not NATIVE_BF16, reason="no native bf16 on this CPU: the default recipe trains in fp32 here"
)
def test_bf16_mixed_training_stays_finite_and_close_to_fp32(
    learning_runs: dict[str, tuple[Path, str]],
) -> None:
    fp32, bf16, out = (
        _metrics(learning_runs["fp32"]),
        _metrics(learning_runs["bf16"]),
        learning_runs["bf16"][1],
    )
    assert bf16["steps"] == fp32["steps"] == BF16_STEPS
    # Every step's loss was finite (a non-finite one is skipped with this warning, five abort the run).
    assert "non-finite training loss" not in out
    for stage in ("val", "test"):
        assert bf16[stage] and all(v is not None and math.isfinite(v) for v in bf16[stage].values()), bf16
    difference = abs(bf16["val"]["abs_rel"] - fp32["val"]["abs_rel"]) / fp32["val"]["abs_rel"]
    assert difference <= BF16_TOLERANCE, (bf16["val"], fp32["val"])
