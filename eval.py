"""Evaluate a checkpoint: ``python eval.py ckpt_path=PATH [data=kitti_eigen data.root=DIR] [eval=...]``.

A thin Hydra shim over :func:`undemon.eval.runner.run_from_config` (conf/eval.yaml lists the options).
Errors the project raises on purpose (a missing or unsafe checkpoint, bad data, a config that cannot
work, no ``ckpt_path``) are printed as one ``error: ...`` line with exit status 1 and no traceback; no
output file is written then.

Without ``data=``, the checkpoint's own data config is evaluated and ``data.KEY=VALUE`` overrides change
it (e.g. ``data.root=/elsewhere``): they are handed over as ``++data_overrides.KEY=VALUE``, because there
is no ``data`` node to override before the checkpoint has been read.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# paths.root_dir defaults to this folder (conf/paths/default.yaml), wherever the command runs from.
os.environ.setdefault("UNDEMON_ROOT", str(Path(__file__).resolve().parent))

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from undemon.errors import ConfigError, UndemonError
from undemon.eval.runner import data_override_argv, run_from_config
from undemon.resolvers import register_configs

register_configs()


def _fail(err: UndemonError) -> None:
    print(f"error: {err}", file=sys.stderr, flush=True)
    sys.exit(1)


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        if OmegaConf.is_missing(cfg, "ckpt_path"):
            raise ConfigError("ckpt_path", "is required: python eval.py ckpt_path=RUN/checkpoints/last.ckpt")
        report = run_from_config(cfg, output_dir)
    except UndemonError as err:
        _fail(err)
    print((output_dir / "metrics.md").read_text())
    print(f"{report['protocol']}: results in {output_dir}")


if __name__ == "__main__":
    sys.argv = data_override_argv(sys.argv)
    main()
