"""The recipes of docs/extending.md, done from outside ``src/``: each test is what its section says."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from model_configs import model_dict
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_cli import REPO_ROOT, run, train_cmd

from undemon.config import DataConfig, to_dataclass
from undemon.errors import ConfigError

TESTS = Path(__file__).resolve().parent
#: The researcher's own configs (a data option), beside their code (the package ``extending``).
SEARCHPATH = f"hydra.searchpath=[file://{TESTS / 'extending' / 'conf'}]"


def _env() -> dict[str, str]:
    """The environment of a run whose ``_target_`` names a class of tests/extending (``extending.*``)."""
    path = os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path}


# ------------------------------------------------------------------------------------- a loss term
#: The line of docs/extending.md: the term's module is importable (PYTHONPATH), the config names it.
TERM = "+model.loss.terms.Lmin={_target_: extending.loss_terms.MinimumReprojection, weight: 0.5}"
TERMS = ("L1ap", "L2ap", "L3ap", "Lds", "Llr", "Lmin")


def test_a_loss_term_of_ones_own_trains_is_logged_and_summed(tiny_dataset: Path, tmp_path: Path) -> None:
    """A term defined under tests/ (``extending.loss_terms``), added by config: it trains, appears as
    ``train/<its name>`` in the run's event file, and ``train/total`` is the sum of the listed terms."""
    run_dir = tmp_path / "run"
    overrides = ("model=d_dis_p", TERM, f"data.root={tiny_dataset}", f"hydra.run.dir={run_dir}")
    steps = (
        "trainer.max_steps=3",
        "trainer.val_check_interval=3",
        "trainer.log_every_n_steps=1",
        "test=false",
    )
    status, out = run(train_cmd(*overrides, *steps), tmp_path / "train.log", env=_env())
    assert status == 0, out[-3000:]
    acc = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    values = {tag: {e.step: e.value for e in acc.Scalars(f"train/{tag}")} for tag in (*TERMS, "total")}
    assert len(values["Lmin"]) == 3 and all(v > 0 for v in values["Lmin"].values())
    for step, total in values["total"].items():
        assert total == pytest.approx(sum(values[t][step] for t in TERMS), rel=1e-5), step


# --------------------------------------------------------------------------------------- a dataset
def texture_root(root: Path) -> Path:
    """The folder ``ShiftedTextureDataset`` reads: its calibration and three split lists of seeds."""
    root.mkdir(parents=True)
    (root / "rig.yaml").write_text("focal: 64.0\nbaseline: 0.5\n")
    for name, seeds in (("train", range(6)), ("val", range(6, 8)), ("test", range(8, 10))):
        (root / f"{name}.txt").write_text("".join(f"{s}\n" for s in seeds))
    return root


def test_a_dataset_of_ones_own_trains_with_train_py(tmp_path: Path) -> None:
    """``python train.py hydra.searchpath=[file://DIR] data=shifted_texture``: a few steps, validated and
    tested on its depth ground truth, the checkpoint ranked by val/abs_rel, the baseline row computed,
    with no line of ``src/`` naming the dataset."""
    root = texture_root(tmp_path / "texture")
    run_dir = tmp_path / "run"
    cmd = train_cmd(
        SEARCHPATH,
        "data=shifted_texture",
        f"data.root={root}",
        "model=d",
        "data.num_frames=1",
        "data.height=64",
        "data.width=128",
        "data.batch_size=2",
        "data.num_workers=0",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.log_every_n_steps=1",
        "trainer.num_sanity_val_steps=0",
        "trainer.enable_model_summary=false",
        "trainer.enable_progress_bar=false",
        "callbacks.image_grids=null",
        "callbacks.progress_bar=null",
        "test_ckpt=last",
        f"paths.log_dir={tmp_path / 'logs'}",
        f"hydra.run.dir={run_dir}",
        fast=False,
    )
    status, out = run(cmd, tmp_path / "train.log", env=_env())
    assert status == 0, out[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["steps"] == 2 and metrics["test"]["abs_rel"] > 0
    assert metrics["baseline"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)  # the mean of a constant depth
    assert metrics["protocol"]["gt_source"] == "constant disparity"
    assert re.fullmatch(r"step_0000002-abs_rel_[\d.]+\.ckpt", Path(metrics["best_ckpt"]).name)


def test_a_bad_option_of_ones_own_dataset_names_its_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.syspath_prepend(str(TESTS))
    root = texture_root(tmp_path / "texture")
    GlobalHydra.instance().clear()
    with initialize(config_path="../conf", version_base="1.3"):
        for override, expected in (
            (
                "data.dataset.disparity_px=four",
                "'data.dataset.disparity_px': ShiftedTextureDataset expects an",
            ),
            (
                "+data.dataset.disparity=4",
                "'data.dataset.disparity': not an argument of ShiftedTextureDataset",
            ),
        ):
            cfg = compose(
                "train", overrides=[SEARCHPATH, "data=shifted_texture", f"data.root={root}", override]
            )
            with pytest.raises(ConfigError, match=re.escape(expected)) as err:
                to_dataclass(cfg.data, DataConfig).validate()
            assert "\n" not in str(err.value)
        with pytest.raises(ConfigCompositionException, match=r"data\.hieght"):  # shared keys stay typed
            compose("train", overrides=[SEARCHPATH, "data=shifted_texture", "data.hieght=64"])
    GlobalHydra.instance().clear()


# ---------------------------------------------------------------------------- a protocol detail
def test_a_changed_cap_and_crop_are_named_in_metrics_md(tiny_dataset: Path, tmp_path: Path) -> None:
    """``python eval.py ... eval.max_depth=30 eval.crop=eigen``: the title of metrics.md names the cap and
    the crop, and the table says the paper has no rows at those settings."""
    from undemon.model import UnDEMoN

    torch.manual_seed(0)
    model = UnDEMoN(model=model_dict("d"), height=64, width=192, num_frames=1)
    ckpt = tmp_path / "d.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, ckpt)
    out = tmp_path / "eval"
    cmd = [
        sys.executable,
        str(REPO_ROOT / "eval.py"),
        f"ckpt_path={ckpt}",
        "data=synthetic",
        f"data.root={tiny_dataset}",
        "data.synthetic.preset=tiny",
        "eval.max_depth=30",
        "eval.crop=eigen",
        "num_workers=0",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={out}",
    ]
    status, log = run(cmd, tmp_path / "eval.log")
    assert status == 0, log[-3000:]
    title, _, caption = (out / "metrics.md").read_text().splitlines()[:3]
    assert title.startswith("# eigen evaluation: ") and "(eigen crop, depth 0.001-30 m, GT lidar_x" in title
    assert caption.startswith("Published rows: none at these settings")
    report = json.loads((out / "eval_metrics.json").read_text())
    assert (report["settings"]["max_depth"], report["settings"]["crop"]) == (30.0, "eigen")
