"""Hydra's side of the configs: the ``undemon_*`` resolvers the YAML files use, and
:func:`register_configs`, which the entry points (and ``tests/conftest.py``) call before Hydra composes.

Resolvers: ``undemon_run_dir`` (the run directory: an explicit ``paths.output_dir``, the resumed run's, or
a fresh one), ``undemon_job_dir`` (a sweep job's directory named by its overrides),
``undemon_config_groups`` (the group lines of an entry point's ``--help``), ``undemon_val_monitor`` and
``undemon_checkpoint_filename`` (the checkpoint monitor of a data mode) and ``undemon_cpu_precision``,
``undemon_num_workers`` (:mod:`undemon.machine`). Composing a config imports no torch.
"""

from __future__ import annotations

import hashlib
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from undemon.config import (
    PROTOCOLS,
    EvalRunConfig,
    PredictConfig,
    TrainConfig,
    checkpoint_filename,
    val_monitor,
)
from undemon.machine import cpu_precision, num_workers


def _run_dir(resume: str | None, default: str, *, _root_: DictConfig | None = None) -> str:
    """``hydra.run.dir``: an overridden ``paths.output_dir``, else the resumed run's directory if
    ``resume`` is set, else the fresh default. So a run's outputs and the config Hydra writes beside them
    (``.hydra/``) share one directory whichever of the two the user names."""
    explicit = _explicit_output_dir(_root_)
    if explicit is not None:
        return explicit
    return str(resume) if resume not in (None, "", "None", "null") else default


def _explicit_output_dir(root: DictConfig | None) -> str | None:
    """``paths.output_dir`` when it was set to a directory of its own (not the default, which follows
    Hydra's run directory: ``${hydra:runtime.output_dir}``), else ``None``."""
    if root is None or "paths" not in root:
        return None
    raw = OmegaConf.to_container(root.paths, resolve=False).get("output_dir")
    if raw is None or "hydra:" in str(raw):
        return None
    return str(root.paths.output_dir)


def config_groups_help(*groups: str) -> str:
    """The ``--help`` lines ``group: option, option`` of the named config groups only
    (``${undemon_config_groups:data,eval,paths}`` in a ``hydra.help.template``): eval.py and predict.py
    share the ``conf/`` folder with train.py, and Hydra's ``$APP_CONFIG_GROUPS`` would list every group."""
    if not groups:
        return "(none: every option is a key=value below)\n"
    from hydra.core.global_hydra import GlobalHydra

    loader = GlobalHydra.instance().config_loader()
    return "".join(f"{group}: {', '.join(sorted(loader.get_group_options(group)))}\n" for group in groups)


#: Longest sweep-job directory name built from the overrides (file systems allow 255 bytes).
_MAX_JOB_DIR = 240


def job_dir_name(override_dirname: str, num: Any) -> str:
    """A sweep job's sub-directory: its overrides, e.g. ``model=d,seed=1`` (``hydra.job.override_dirname``;
    ``${undemon_job_dir:${hydra.job.override_dirname},${hydra.job.num}}``). A path value becomes its last
    component and a short hash of the whole (``data.root=tiny~3f2a1c``), so the job stays one readable
    directory; a name still too long for the file system is cut and given a hash of the whole; a job
    without overrides is named by its number."""

    def digest(text: str, n: int) -> str:
        return hashlib.sha1(text.encode()).hexdigest()[:n]

    items = []
    for item in str(override_dirname).split(","):
        key, eq, value = item.rpartition("=") if "=" in item else ("", "", item)
        if "/" in value or "\\" in value:
            tail = value.rstrip("/\\").replace("\\", "/").rsplit("/", 1)[-1] or "root"
            value = f"{tail}~{digest(value, 6)}"
        items.append(f"{key}{eq}{value}")
    name = ",".join(items).replace("/", "_").replace("\\", "_")
    if not name:
        return str(num)
    if len(name.encode()) > _MAX_JOB_DIR:
        name = name.encode()[: _MAX_JOB_DIR - 11].decode(errors="ignore") + "-" + digest(name, 10)
    return name


#: Every resolver the configs use, by name.
RESOLVERS: dict[str, Any] = {
    "undemon_run_dir": _run_dir,
    "undemon_cpu_precision": cpu_precision,
    "undemon_num_workers": num_workers,
    "undemon_val_monitor": val_monitor,
    "undemon_checkpoint_filename": checkpoint_filename,
    "undemon_config_groups": config_groups_help,
    "undemon_job_dir": job_dir_name,
}


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (``train_schema``, ``eval_schema``, ``predict_schema``) and
    register the ``undemon_*`` resolvers; idempotent. The entry points call it before composing."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="eval_schema", node=EvalRunConfig)
    cs.store(name="predict_schema", node=PredictConfig)
    for name, schema in PROTOCOLS.items():
        # Outside the eval group, so that the schemas are not among its options (eval.py --help).
        cs.store(group="schema/eval", name=name, node=schema)
    for name, resolver in RESOLVERS.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, resolver)
