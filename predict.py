"""Predict disparity and metric depth for your own images or videos with a trained checkpoint.

    python predict.py ckpt_path=runs/.../checkpoints/last.ckpt input=photos/ output=predictions/

Options and defaults: conf/predict.yaml; behaviour: undemon.predict. Exits 1 on a fatal error (one line,
no traceback) and also when any input could not be read (after writing all the others).
"""

from __future__ import annotations

import dataclasses
import logging
import sys

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue

from undemon.config import PredictConfig, to_dataclass
from undemon.errors import ConfigError, UndemonError
from undemon.resolvers import register_configs

log = logging.getLogger("predict")
register_configs()


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    from undemon.predict import run  # imported here so that --help and config errors stay fast

    try:
        try:
            OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
        except MissingMandatoryValue as err:
            raise ConfigError(
                str(err.full_key), "is required, e.g. ckpt_path=last.ckpt input=img.png output=out"
            ) from None
        options = to_dataclass(cfg, PredictConfig)
        result = run(**dataclasses.asdict(options))
    except UndemonError as err:
        log.error("%s", err)
        sys.exit(1)
    log.info("%s", result.summary())
    if result.failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
