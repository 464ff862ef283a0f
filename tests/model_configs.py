"""The shipped ablations' model configs (``conf/model/*.yaml``, composed as train.py composes them), for
tests that build an :class:`~undemon.model.UnDEMoN` directly."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir

from undemon.config import ModelConfig, dataclass_to_dict, to_dataclass

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def model_config(name: str = "d_dis_p", *overrides: str, **fields: Any) -> ModelConfig:
    """``conf/model/<name>.yaml`` on the schema's defaults (with Hydra ``overrides`` such as
    ``model.loss.terms.L1ap.mask_out_of_view=true``), then ``fields`` replaced (e.g. ``init_disp=0.03``).
    The KITTI data group is composed because its recipe changes nothing of the model."""
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("train", overrides=["data=kitti_eigen", f"model={name}", *overrides])
    return dataclasses.replace(to_dataclass(cfg.model, ModelConfig), **fields)


def model_dict(name: str = "d_dis_p", *overrides: str, **fields: Any) -> dict[str, Any]:
    """`model_config` as the plain mapping a checkpoint's hyperparameters hold."""
    return dataclass_to_dict(model_config(name, *overrides, **fields))
