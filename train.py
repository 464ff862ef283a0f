"""Train UnDEMoN 2.0: ``python train.py [overrides]`` (see conf/train.yaml and the README).

A thin Hydra shim: the logic is :func:`undemon.train.run`. Errors the project raises on purpose
(:class:`undemon.errors.UndemonError`: a config that cannot work, bad data, an aborted training) are
printed as one ``error: ...`` line with exit status 1, without a traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# paths.root_dir defaults to this folder (conf/paths/default.yaml), wherever the command runs from.
os.environ.setdefault("UNDEMON_ROOT", str(Path(__file__).resolve().parent))
# OpenMP threads that busy-wait between parallel regions burn the cores other processes (data workers,
# other jobs) need: with the default (active) policy a training step on a shared machine takes several
# times more CPU and wall time. Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from undemon.errors import ConfigError, UndemonError
from undemon.resolvers import register_configs
from undemon.train import objective, resume_argv, run

register_configs()


def _fail(err: UndemonError) -> None:
    print(f"error: {err}", file=sys.stderr, flush=True)
    sys.exit(1)


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    try:
        result = run(cfg)
    except UndemonError as err:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            # Let the other sweep jobs run; Hydra reports the failed job at the end.
            print(f"error: {err}", file=sys.stderr, flush=True)
            raise
        _fail(err)
        return None
    # The objective for sweepers (Optuna): the configured val/ or test/ metric.
    value = objective(result, cfg.optimized_metric)
    if value is None and HydraConfig.get().mode == RunMode.MULTIRUN:
        raise ConfigError("optimized_metric", f"{cfg.optimized_metric} was not logged by this run")
    return value


if __name__ == "__main__":
    try:
        sys.argv = resume_argv(sys.argv)
    except UndemonError as err:
        _fail(err)
    main()
