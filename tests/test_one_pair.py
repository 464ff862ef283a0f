"""A user's one-pair stereo folder trains to the end and learns (issue 22): the README's own-rig line on a
real pair, Middlebury's Motorcycle (741x500, shipped with scikit-image), at 160x192 for 600 steps.

Before the fix, SSIM's hand-written backward divided by factors of its own numerator: on a window whose
two images are exactly anti-correlated (or both flat) they are 0, so a finite loss had a NaN gradient;
this very run went non-finite at step 326 and aborted at 330 (``docs/results.md`` §8). The test asserts
the run ends, no step was skipped, and DispNet alone (no semi-global matching) predicts the pair's
ground truth clearly better than a constant disparity.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from train_cli import run_script

pytestmark = pytest.mark.slow

SIZE = (160, 192)
STEPS = 600
#: DispNet's end-point error / that of the ground truth's median disparity everywhere, at most.
EPE_RATIO_MAX = 0.5


def motorcycle_folder(root: Path) -> Path:
    """Middlebury 2014's Motorcycle pair as a stereo folder: views, calib.yaml, ``disp/`` (inf: unknown)."""
    data = pytest.importorskip("skimage.data")
    left, right, disp = data.stereo_motorcycle()
    for sub in ("left", "right", "disp"):
        (root / sub).mkdir(parents=True)
    Image.fromarray(left).save(root / "left" / "motorcycle.png")
    Image.fromarray(right).save(root / "right" / "motorcycle.png")
    np.save(root / "disp" / "motorcycle.npy", disp.astype(np.float32))
    # Middlebury's calib.txt scaled to this quarter-size pair: focal 3979.911 / 4 px, baseline 193.001 mm.
    (root / "calib.yaml").write_text("focal: 994.978\nbaseline: 0.193001\n")
    return root


@pytest.mark.timeout(1800)
def test_one_real_pair_trains_past_the_old_nan_and_learns(tmp_path: Path) -> None:
    rig = motorcycle_folder(tmp_path / "rig")
    run_dir = tmp_path / "run"
    # The README line and its recipe (bf16 where the CPU has it, the machine's threads), smaller and shorter:
    # the run of docs/results.md §8.2 that went NaN at step 326 before the fix.
    done = run_script(
        "train.py",
        [
            "data=stereo_folder",
            f"data.root={rig}",
            f"data.height={SIZE[0]}",
            f"data.width={SIZE[1]}",
            f"trainer.max_steps={STEPS}",
            f"hydra.run.dir={run_dir}",
            f"paths.log_dir={tmp_path / 'logs'}",
            "trainer.log_every_n_steps=10",
            "callbacks.progress_bar=null",
            "trainer.enable_progress_bar=false",
        ],
        tmp_path,
        timeout=1500,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-3000:]
    assert "non-finite" not in out, out[-3000:]
    assert json.loads((run_dir / "metrics.json").read_text())["steps"] == STEPS

    scored = tmp_path / "eval"
    done = run_script(
        "eval.py",
        [
            f"ckpt_path={run_dir}/checkpoints/last.ckpt",
            "eval=stereo_folder",
            "eval.semiglobal.enabled=false",
            f"hydra.run.dir={scored}",
            "num_workers=0",
        ],
        tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    epe = json.loads((scored / "eval_metrics.json").read_text())["metrics"]["epe"]
    gt = np.load(rig / "disp" / "motorcycle.npy")
    known = gt[np.isfinite(gt)]
    constant = float(np.abs(known - np.median(known)).mean())
    assert epe <= EPE_RATIO_MAX * constant, f"DispNet EPE {epe:.2f} px vs constant {constant:.2f} px"
