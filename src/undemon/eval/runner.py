"""Evaluate trained networks on a split, following one protocol, and write the results; and ``eval.py``'s
job on its composed config.

No Hydra in here: :func:`evaluate` takes the networks, the dataset root, the split file, the protocol's
settings (one schema per protocol, :data:`undemon.config.PROTOCOLS`) and how to run
(:class:`~undemon.config.EvalRuntimeConfig`); :func:`run_from_config` builds those from ``eval.py``'s
config. The protocols themselves are :mod:`undemon.eval.protocols`.

Files written into ``output_dir`` (each atomically, and only once every number has been computed, so a
failing run leaves none of them): ``eval_metrics.json`` (metrics, counts, split file, data root, the
protocol's settings), ``per_image.csv`` (``per_snippet.csv`` for odometry), ``metrics.md`` (a title
naming the protocol's settings, our row under the paper's at those settings, or a line saying the
paper has none there), ``disparities.npy`` (+ ``disparities_pp.npy``) with ``save_predictions``, and
the protocol's own files.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torch import nn

from undemon.checkpoint import build_nets
from undemon.config import (
    DataConfig,
    EvalRuntimeConfig,
    ProtocolConfig,
    config_error,
    protocol_config,
    to_dataclass,
)
from undemon.data.base import dataset_target, option_names
from undemon.data.datamodule import dataset_root, prepare_synthetic_world, split_path
from undemon.errors import ConfigError
from undemon.eval.protocol import Job, Protocol, bytes_writer
from undemon.eval.protocols import BY_SCHEMA, protocol_for
from undemon.eval.published import published_caption, published_rows
from undemon.kitti.splits import parse_split_file
from undemon.report import comparison_table


def evaluate(
    dispnet: nn.Module | None,
    dataset_root: str | Path,
    split_file: str | Path | None,
    settings: ProtocolConfig,
    output_dir: str | Path,
    *,
    posenet: nn.Module | None = None,
    size: tuple[int, int] = (256, 512),
    dataset_options: Mapping[str, Any] | None = None,
    runtime: EvalRuntimeConfig | None = None,
    info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the model pass and the protocol's metrics, then write the result files into ``output_dir``.

    Args:
        dispnet: the depth network (the DispNet protocols).
        dataset_root: the folder the split's lines are relative to (KITTI raw root, the KITTI 2015 root
            holding ``training/``, the odometry root holding ``sequences/`` and ``poses/``, the stereo
            folder).
        split_file: the split list (monodepth2, monodepth or odometry format; a stereo folder's list of
            left file names, or ``None`` for every pair of the folder with ground truth).
        settings: the protocol: an instance of its schema (e.g. :class:`~undemon.config.EigenConfig`).
        output_dir: where the files go (created).
        posenet: the pose network (``odometry``).
        size: network input ``(H, W)`` (the checkpoint's).
        dataset_options: options of the protocol's dataset (e.g. ``image_ext``), as a data config's
            ``dataset`` node holds them.
        runtime: device, backend, batch size, ... (default: :class:`EvalRuntimeConfig`'s).
        info: extra provenance for ``eval_metrics.json`` (e.g. the checkpoint path, the data config).

    Returns:
        The content of ``eval_metrics.json``.

    Raises:
        DataError / ConfigError: bad input, named by file or key; no file is written then.
    """
    settings = protocol_config(settings)
    runtime = runtime if runtime is not None else EvalRuntimeConfig()
    runtime.validate()
    protocol = protocol_for(settings)
    root = Path(dataset_root)
    split = None if split_file is None else Path(split_file)
    net = posenet if protocol.scores_posenet else dispnet
    if net is None:
        needed = "PoseNet" if protocol.scores_posenet else "DispNet"
        raise ConfigError("eval.protocol", f"{settings.protocol} needs a {needed}")
    if split is None and protocol.needs_split:
        raise ConfigError("split", f"eval.protocol={settings.protocol} needs a split file")
    entries = parse_split_file(split) if split is not None and protocol.needs_split else []
    job = Job(root, split, entries, size, dict(dataset_options or {}), settings, runtime, {})
    result = protocol.run(net, job)

    evaluated = result.counts.get("num_images", 0) + result.counts.get("num_skipped", 0)
    report: dict[str, Any] = {
        "protocol": settings.protocol,
        "metrics": result.metrics,
        "counts": result.counts,
        "split_file": None if split is None else str(split.resolve()),
        "data_root": str(root.resolve()),
        "num_split_lines": len(job.entries) if protocol.needs_split else evaluated,
        "model_size": list(size),
        "settings": asdict(settings),
        **({"info": dict(info)} if info else {}),
        "timing_s": job.timing,
    }
    if protocol.scores_posenet:
        report["table"] = result.rows
    report.update(result.report)
    if split is None:
        what = f"{evaluated} pairs of {root} with ground truth"
    else:
        what = f"{report['num_split_lines']} lines of {split.name}"
    published = published_rows(result.published, settings)
    table = (
        f"# {settings.protocol} evaluation: {what} ({protocol.describe(settings)})\n\n"
        f"{published_caption(result.published, settings)}\n\n"
        + comparison_table(result.rows, published=published, columns=result.columns)
        + result.markdown
    )
    files = {
        **result.files,
        "metrics.md": bytes_writer(table.encode()),
        "eval_metrics.json": bytes_writer((json.dumps(report, indent=2) + "\n").encode()),
    }
    output_dir = Path(output_dir)
    for name, write in files.items():
        write(output_dir / name)
    return report


# --------------------------------------------------------------------------------------------------
# From a plain config (eval.py)
# --------------------------------------------------------------------------------------------------


def data_override_argv(argv: Sequence[str]) -> list[str]:
    """``eval.py``'s command line with ``data.KEY=V`` turned into ``++data_overrides.KEY=V`` when no
    ``data=<group>`` is chosen (the checkpoint's data config is then changed by them); else unchanged."""
    args = list(argv[1:])
    keys = [a.split("=", 1)[0].lstrip("+~") for a in args]
    if "data" in keys:
        return list(argv)
    out = [
        f"++data_overrides.{a.lstrip('+').split('.', 1)[1]}" if k.startswith("data.") else a
        for a, k in zip(args, keys, strict=True)
    ]
    return [argv[0], *out]


def _plain(node: Any) -> Any:
    """A config node as plain containers (resolved)."""
    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True)
    return node


def run_from_config(cfg: DictConfig | Mapping[str, Any], output_dir: str | Path) -> dict[str, Any]:
    """``eval.py``'s job on its composed config (:class:`~undemon.config.EvalRunConfig`): ``ckpt_path``,
    ``data``, ``eval`` (the protocol), optionally ``split`` (a split file overriding the data's test
    split) and the runtime keys (``device``, ``batch_size``, ...).

    Without ``data`` (``null``, the default), the data the checkpoint was trained on is evaluated: its data
    config is in the checkpoint's ``hyper_parameters['data']`` (a checkpoint without one is a ConfigError
    naming ``data``). The dataset follows the protocol (:func:`data_for_protocol`): the synthetic world
    switches to the protocol's dataset, real data must already be of it. The split comes from the config
    alone (a protocol that needs none: every sample with ground truth); the synthetic world is generated
    only when it is missing (it is the data to evaluate). A ``data`` given in the config is checked
    against the protocol before the checkpoint is read.
    """
    settings = protocol_config(cfg["eval"])
    protocol = protocol_for(settings)
    keys = [f.name for f in fields(EvalRuntimeConfig)]
    runtime = to_dataclass({k: cfg.get(k) for k in keys if k in cfg}, EvalRuntimeConfig)
    runtime.validate()
    checkpoint = Path(cfg["ckpt_path"])
    data_node = cfg.get("data")
    changes = _plain(cfg.get("data_overrides") or {})
    # Checked before the checkpoint is read: a mistyped data key or a data/protocol mismatch fails at once.
    if data_node is not None:
        data_for_protocol(to_dataclass(data_node, DataConfig, "data"), protocol)
    else:
        try:  # the keys and types of the changes (the mandatory keys come with the checkpoint's data)
            OmegaConf.merge(OmegaConf.structured(DataConfig), changes)
        except OmegaConfBaseException as err:
            raise config_error(err, "data") from None
    dispnet, posenet, hparams = build_nets(checkpoint, need_posenet=protocol.scores_posenet)
    data_source = "config"
    if data_node is None:
        stored, data_source = hparams.get("data"), "checkpoint"
        if stored is None:
            raise ConfigError(
                "data",
                f"{checkpoint} does not record the data it was trained on (written before checkpoints "
                "stored it): name the data, e.g. data=synthetic or data=kitti_eigen data.root=DIR",
            )
        data_node = OmegaConf.merge(_plain(stored), changes)
    data = data_for_protocol(to_dataclass(data_node, DataConfig, "data"), protocol)
    data.height, data.width = int(hparams["height"]), int(hparams["width"])
    split = cfg.get("split") or split_path(data, "test")
    if split is None and protocol.needs_split:
        raise ConfigError(
            "split", f"{data.dataset_class().__name__} data has no default test split: set split=<split file>"
        )
    prepare_synthetic_world(data)
    info = {
        "checkpoint": str(checkpoint.resolve()),
        "data": asdict(data),
        "data_from": data_source,
        "hyper_parameters": hparams,
    }
    return evaluate(
        dispnet,
        dataset_root(data),
        split,
        settings,
        output_dir,
        posenet=posenet,
        size=(data.height, data.width),
        dataset_options=data.dataset_options(),
        runtime=runtime,
        info=info,
    )


def data_for_protocol(data: DataConfig, protocol: Protocol) -> DataConfig:
    """``data`` of the protocol's dataset, validated: the synthetic world switches to the protocol's
    dataset (its tree of the world; of the options, those that dataset takes carry over).

    Raises:
        ConfigError: a protocol whose dataset the synthetic world does not hold, or real data of another
            dataset than the protocol reads (naming the protocol that reads it, if one does).
    """
    wanted = protocol.dataset
    if data.synthetic is not None:
        if wanted.synthetic_tree is None:
            raise ConfigError(
                "data",
                f"eval={protocol.settings.protocol} reads {wanted.__name__} data, which the synthetic world"
                f" has none of: name that data ({wanted.root_layout}), e.g. data=<option> data.root=DIR",
            )
        options = {k: v for k, v in data.dataset_options().items() if k in option_names(wanted)}
        data.dataset = {"_target_": dataset_target(wanted), **options}
    data.validate()
    have = data.dataset_class()
    if not issubclass(have, wanted):
        readers = [p.settings.protocol for p in BY_SCHEMA.values() if issubclass(have, p.dataset)]
        raise ConfigError(
            "data.dataset._target_",
            f"eval.protocol={protocol.settings.protocol} reads {wanted.__name__} data, but data.dataset is"
            f" {have.__name__}" + (f" (eval={readers[0]} evaluates that)" if readers else ""),
        )
    return data
