"""docs/extending.md, "Add a loss term", done as a user would: a term defined outside src/ (tests/extending),
added by config, trains, appears as train/<its name> in the run's event file and is part of the total."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_cli import run, train_cmd

pytestmark = pytest.mark.slow

TESTS = Path(__file__).resolve().parent
#: The line of docs/extending.md: the term's module is importable (PYTHONPATH), the config names it.
TERM = "+model.loss.terms.Lmin={_target_: extending.loss_terms.MinimumReprojection, weight: 0.5}"
TERMS = ("L1ap", "L2ap", "L3ap", "Lds", "Llr", "Lmin")


def test_a_loss_term_from_outside_src_trains_and_is_logged_and_summed(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, (str(TESTS), os.environ.get("PYTHONPATH"))))
    )
    run_dir = tmp_path / "run"
    overrides = ("model=d_dis_p", TERM, f"data.root={tiny_dataset}", f"hydra.run.dir={run_dir}")
    steps = (
        "trainer.max_steps=6",
        "trainer.val_check_interval=6",
        "trainer.log_every_n_steps=1",
        "test=false",
    )
    status, out = run(train_cmd(*overrides, *steps), tmp_path / "train.log")
    assert status == 0, out[-3000:]
    acc = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    values = {tag: {e.step: e.value for e in acc.Scalars(f"train/{tag}")} for tag in (*TERMS, "total")}
    assert len(values["Lmin"]) == 6 and all(v > 0 for v in values["Lmin"].values())
    # The total is the sum of the listed terms, the new one included.
    for step, total in values["total"].items():
        assert total == pytest.approx(sum(values[t][step] for t in TERMS), rel=1e-5), step
