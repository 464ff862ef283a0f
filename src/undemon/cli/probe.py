"""``undemon-probe``: does a trained model's DISNet use the disparity it is given?

Usage::

    undemon-probe CKPT [--root DIR] [--split val|train|test] [--frames 8] [--json FILE]

Loads the checkpoint's DispNet and DISNet (a ``model=d_dis`` or ``d_dis_p`` run), takes ``--frames``
samples spread evenly over the split of the checkpoint's own data (``--root`` points it elsewhere) and
prints :func:`undemon.probe.disparity_sensitivity` (DISNet's and BIS's L1 errors with the true, zero,
constant, shuffled, halved and direction-flipped disparities, each also as a ratio to the true one) and
:func:`undemon.probe.sampler_shift` (DISNet's measured shift for constant disparities of 0, 1/4, 1/2 and
3/4 of ``max_disp``) and :func:`undemon.probe.term_gradients` (the RMS and cosine of L1ap's and L2ap's
gradients on DispNet's finest disparity for the same frames). ``--json`` writes the same figures.

A checkpoint written before DISNet took its disparity through ``DISNet.sample`` (its ``model`` has no
``disnet`` entry) was trained on ``[source, d]`` with an unsigned, unscaled disparity; it is probed in that
encoding, so its figures are what it learnt.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from undemon.checkpoint import load_checkpoint
from undemon.data.datamodule import StereoDataModule
from undemon.data.datasets import collate
from undemon.errors import DataError, UndemonError
from undemon.model import UnDEMoN
from undemon.nets.disnet import DISNet
from undemon.probe import disparity_sensitivity, sampler_shift, term_gradients

#: The terms whose gradients on DispNet's disparity `term_gradients` compares.
GRADIENT_TERMS: tuple[str, str] = ("L1ap", "L2ap")
#: Constant disparities of `sampler_shift`, as fractions of ``max_disp``.
SHIFT_FRACTIONS: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75)


class _UnsignedDISNet(DISNet):
    """The encoding DISNet had before ``DISNet.sample``: ``[source, d]`` raw, the same for both views."""

    def sample(self, source: Tensor, disp: Tensor, to_left: Tensor) -> list[Tensor]:
        return list(self(torch.cat((source, disp), dim=1)))


def load(ckpt: Path) -> tuple[UnDEMoN, dict[str, Any]]:
    """The checkpoint's model in eval mode on the CPU and its hyperparameters."""
    state_dict, hparams = load_checkpoint(ckpt)
    legacy = "disnet" not in hparams["model"]
    if legacy:  # its L2ap node predates the term's detach_disparity argument
        for node in hparams["model"]["loss"]["terms"].values():
            if node.get("_target_") == "undemon.terms.DISNetAppearance":
                node.setdefault("detach_disparity", False)
    arguments: dict[str, Any] = {k: hparams.get(k) for k in inspect.signature(UnDEMoN).parameters}
    model = UnDEMoN(**arguments)
    if not model.has_disnet:
        raise DataError(ckpt, "the run has no DISNet (model=d): nothing to probe")
    if legacy:
        model.disnet = _UnsignedDISNet(disp_gain=1.0, mirror=False)
    model.load_state_dict(state_dict)
    return model.eval(), hparams


def probe_batch(hparams: dict[str, Any], root: Path | None, split: str, frames: int) -> dict[str, Any]:
    """``frames`` samples spread evenly over ``split`` of the checkpoint's data, collated."""
    data = dict(hparams["data"] or {})
    if root is not None:
        data["root"] = str(root)
    data["augment"] = {**dict(data.get("augment") or {}), "enabled": False}
    dataset = StereoDataModule(data).build_dataset(split)
    if dataset is None or len(dataset) < 2:
        raise DataError(Path(data.get("root", "?")), f"the {split} split has fewer than 2 samples")
    n = min(frames, len(dataset))
    indices = [round(i * (len(dataset) - 1) / max(1, n - 1)) for i in range(n)]
    return collate([dataset[i] for i in indices])


def run(ckpt: Path, root: Path | None, split: str, frames: int) -> dict[str, Any]:
    model, hparams = load(ckpt)
    batch = probe_batch(hparams, root, split, frames)
    left, right = batch["left"], batch["right"]
    with torch.no_grad():
        d0 = model.dispnet(left)[0]
    max_disp = float(hparams["model"]["max_disp"])
    return {
        "checkpoint": str(ckpt),
        "frames": int(left.shape[0]),
        "split": split,
        "l1": disparity_sensitivity(model.disnet, left, right, d0[:, 0:1], d0[:, 1:2]),
        "shift": sampler_shift(model.disnet, left, right, [f * max_disp for f in SHIFT_FRACTIONS]),
        "gradients": {k: float(v) for k, v in term_gradients(model, batch, GRADIENT_TERMS).items()},
    }


def format_report(result: dict[str, Any]) -> str:
    dis, bis = result["l1"]["dis"], result["l1"]["bis"]
    lines = [
        f"{result['checkpoint']}: {result['frames']} {result['split']} frames, "
        "L1 of both views' reconstructions (pixels in view)",
        "| disparity | DISNet L1 | DISNet / true | BIS L1 | BIS / true |",
        "|---|---|---|---|---|",
    ]
    for name in dis:
        lines.append(
            f"| {name} | {dis[name]:.4f} | {dis[name] / dis['true']:.3f} | {bis[name]:.4f} | "
            f"{bis[name] / bis['true']:.3f} |"
        )
    lines += [
        "",
        "| constant disparity (px) | DISNet shift, left view (px) | right view (px) |",
        "|---|---|---|",
    ]
    for row in result["shift"]:
        lines.append(f"| {row['disp_px']:.1f} | {row['shift_left_px']:+.2f} | {row['shift_right_px']:+.2f} |")
    g = result["gradients"]
    lines += [
        "",
        f"gradients on DispNet's finest disparity: rms L1ap {g['L1ap_rms']:.3g}, L2ap {g['L2ap_rms']:.3g}, "
        f"cosine {g['cos_L1ap_L2ap']:+.3f}",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="undemon-probe", description=__doc__.split("\n")[0])
    parser.add_argument("ckpt", type=Path)
    parser.add_argument("--root", type=Path, default=None, help="data root (default: the checkpoint's)")
    parser.add_argument("--split", choices=("train", "val", "test"), default="val")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.frames < 2:
        parser.error(f"--frames: at least 2 expected (the shuffled disparities), got {args.frames}")
    try:
        result = run(args.ckpt, args.root, args.split, args.frames)
    except UndemonError as err:
        print(f"undemon-probe: {err}", file=sys.stderr)
        return 1
    print(format_report(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
