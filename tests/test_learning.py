"""Training teaches depth (issue 17): each ablation, trained briefly on the synthetic world, predicts the
test split clearly better than the train-set-mean baseline; and bf16-mixed training of the default
recipe stays finite and lands within a stated tolerance of fp32 on the same steps.

Every other training test checks that files are written; these fail when the losses stop teaching depth
(a sign flipped in a warp, a loss term detached, a sampler misaligned, bf16 losing the gradient).

The learning runs are the default recipe (``conf/experiment/synthetic.yaml``: batch 8, lr 1e-3, the
``default`` world, camera-depth GT) at 32x64 instead of 64x128 (3x cheaper per step, and it learns at
least as fast per step: val abs rel 0.172 vs 0.209 after 200 steps, seed 0) for the first 200 of its
400 steps (``model.optim.total_steps=400``: the full run's lr schedule, first halved at step 240), in
fp32 so that the result does not depend on the CPU's bf16 support. Measured (``docs/results.md`` §7.1),
test abs rel / train-set mean, seed 0: d 0.672, d_dis 0.663, d_dis_p 0.750. Seed 1 stalls at val abs
rel ~0.38 for all three (at 64x128 too): the recipe does not learn from every seed in 200 steps, so the
test uses seed 0, deterministic on the CPU, with RATIO_MAX 0.85 leaving 0.10 over the worst model.

The bf16 comparison runs the recipe itself (64x128, d_dis_p): at 32x64 PoseNet's last convolution sees
a 1x1 map, where oneDNN's bf16 weight gradient comes out non-finite (a torch 2.13 CPU kernel issue,
reproduced on a bare Conv2d), so bf16 training there aborts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from train_cli import finish, start, train_cmd

from undemon.machine import cpu_precision

pytestmark = pytest.mark.slow

SEED = 0
SIZE = (32, 64)
STEPS = 200
#: test abs rel / train-set-mean abs rel must be at most this.
RATIO_MAX = 0.85
#: bf16-mixed vs fp32, d_dis_p at the recipe's 64x128 after BF16_STEPS steps: |val abs rel difference| /
#: fp32 val abs rel at most this (measured: 0.061, seed 0; 0.090 / 0.030 / 0.029 for seeds 0 / 1 / 2 before
#: the paper's L3ap became the recipe's).
BF16_STEPS = 60
BF16_TOLERANCE = 0.20
NATIVE_BF16 = cpu_precision() == "bf16-mixed"


def _overrides(world: Path, run_dir: Path, model: str, precision: str, seed: int = SEED) -> list[str]:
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


@pytest.fixture(scope="module")
def learning_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, str]]:
    """``{name: (metrics.json, console output)}`` of the runs, trained side by side: the three ablations
    (``d``, ``d_dis``, ``d_dis_p``), and ``fp32`` / ``bf16`` (the recipe, where the CPU has native bf16)."""
    from undemon.synth.writer import generate

    base = tmp_path_factory.mktemp("learning")
    world = generate(base / "world", preset="default", seed=0)
    commands = {
        model: _overrides(world, base / model, model, "32-true") for model in ("d", "d_dis", "d_dis_p")
    }
    if NATIVE_BF16:
        for name, precision in (("fp32", "32-true"), ("bf16", "bf16-mixed")):
            commands[name] = _recipe(world, base / name, "d_dis_p", precision, SEED, BF16_STEPS)
    procs = {name: start(train_cmd(*cmd, fast=False), base / f"{name}.log") for name, cmd in commands.items()}
    results = {}
    for name, proc in procs.items():
        status, out = finish(proc, base / f"{name}.log")
        assert status == 0, f"{name}: {out[-3000:]}"
        results[name] = (json.loads((base / name / "metrics.json").read_text()), out)
    return results


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("model", ["d", "d_dis", "d_dis_p"])
def test_training_beats_the_train_set_mean(learning_runs: dict[str, tuple[dict, str]], model: str) -> None:
    result, _ = learning_runs[model]
    assert result["steps"] == STEPS and result["model"] == model
    test, baseline = result["test"], result["baseline"]
    ratio = test["abs_rel"] / baseline["abs_rel"]
    assert ratio <= RATIO_MAX, (
        f"{model}: abs rel {test['abs_rel']:.4f} vs train-set mean {baseline['abs_rel']:.4f}"
    )
    # Not only on average: more pixels within 25 % of the true depth than with the baseline.
    assert test["a1"] > baseline["a1"], (test, baseline)


@pytest.mark.timeout(1800)
@pytest.mark.skipif(
    not NATIVE_BF16, reason="no native bf16 on this CPU: the default recipe trains in fp32 here"
)
def test_bf16_mixed_training_stays_finite_and_close_to_fp32(
    learning_runs: dict[str, tuple[dict, str]],
) -> None:
    (fp32, _), (bf16, out) = learning_runs["fp32"], learning_runs["bf16"]
    assert bf16["steps"] == fp32["steps"] == BF16_STEPS
    # Every step's loss was finite (a non-finite one is skipped with this warning, five abort the run).
    assert "non-finite training loss" not in out
    for stage in ("val", "test"):
        assert bf16[stage] and all(v is not None and math.isfinite(v) for v in bf16[stage].values()), bf16
    difference = abs(bf16["val"]["abs_rel"] - fp32["val"]["abs_rel"]) / fp32["val"]["abs_rel"]
    assert difference <= BF16_TOLERANCE, (bf16["val"], fp32["val"])
