"""Does the Deep Image Sampler use the disparity it is given? Measurements on a trained model.

`disparity_sensitivity` rebuilds both views of a batch with DISNet and with the bilinear sampler (BIS)
from the true disparities and from altered ones (zero, a constant, another sample's, halved, the
opposite direction) and reports each one's L1 error: a sampler that samples gets clearly worse when its
disparity is wrong. `sampler_shift` gives DISNet constant disparities and measures, by cross-correlation,
how far its output is shifted from its source. `term_gradients` gives the RMS and cosine of two loss
terms' gradients on DispNet's finest disparity, and `DisparityGradients` logs them during training.
The command ``undemon-probe`` (`undemon.cli.probe`) runs the three on a checkpoint.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from lightning.pytorch import Callback, LightningModule, Trainer
from torch import Tensor

from undemon.geometry import in_view_mask, warp_horizontal
from undemon.nets.disnet import DISNet

__all__ = ["ALTERATIONS", "DisparityGradients", "disparity_sensitivity", "sampler_shift", "term_gradients"]


def _constant(d: Tensor) -> Tensor:
    return d.mean(dim=(1, 2, 3), keepdim=True).expand_as(d)


#: How `disparity_sensitivity` alters the disparities (each maps ``B,1,H,W`` to the same shape).
ALTERATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "true": lambda d: d,
    "zero": torch.zeros_like,
    "constant": _constant,  # each sample's mean disparity everywhere
    "shuffled": lambda d: d.roll(1, dims=0),  # each image gets the next image's disparities
    "halved": lambda d: 0.5 * d,
}


@torch.no_grad()
def disparity_sensitivity(
    disnet: DISNet, left: Tensor, right: Tensor, d_l: Tensor, d_r: Tensor
) -> dict[str, dict[str, float]]:
    """Mean L1 error of DISNet's and BIS's finest reconstructions of both views, per alteration, over the
    pixels whose match lies inside the other view under the true disparities (the others can only be
    guessed, whatever the disparity).

    Args:
        disnet: the trained DISNet.
        left, right: ``B,3,H,W`` stereo images in [0, 1] (``B >= 2`` for ``shuffled``).
        d_l, d_r: ``B,1,H,W`` DispNet's disparities of the pair (fractions of the width).

    Returns:
        ``{"dis": {name: l1}, "bis": {name: l1}}`` for every key of :data:`ALTERATIONS`, plus
        ``flipped`` (each view rebuilt as if it were the other one: DISNet told the opposite direction,
        BIS shifting the opposite way).
    """
    b = left.shape[0]
    target = torch.cat((left, right))
    source = torch.cat((right, left))
    to_left = torch.arange(2 * b, device=left.device) < b
    out: dict[str, dict[str, float]] = {"dis": {}, "bis": {}}

    def signed(disp: Tensor, direction: Tensor) -> Tensor:
        return torch.where(direction.view(-1, 1, 1, 1), -disp, disp)

    mask = in_view_mask(signed(torch.cat((d_l, d_r)), to_left)).expand_as(target)

    def l1(estimate: Tensor) -> float:
        return float(((estimate - target).abs() * mask).sum() / mask.sum().clamp_min(1.0))

    def record(name: str, disp: Tensor, direction: Tensor) -> None:
        out["dis"][name] = l1(disnet.sample(source, disp, direction)[0])
        out["bis"][name] = l1(warp_horizontal(source, signed(disp, direction)))

    for name, alter in ALTERATIONS.items():
        record(name, torch.cat((alter(d_l), alter(d_r))), to_left)
    record("flipped", torch.cat((d_l, d_r)), ~to_left)
    return out


def _row_shift(output: Tensor, source: Tensor, max_shift: int) -> float:
    """The integer shift ``k`` in ``[-max_shift, max_shift]`` maximising the normalised cross-correlation
    of ``output(x)`` with ``source(x - k)`` over the columns both cover (``C,H,W`` each), refined to
    sub-pixel by a parabola through the peak and its neighbours."""
    w = output.shape[-1]
    scores = []
    for k in range(-max_shift, max_shift + 1):
        lo, hi = max(0, k) + max_shift, min(w, w + k) - max_shift
        a = output[..., lo:hi]
        s = source[..., lo - k : hi - k]
        a, s = a - a.mean(), s - s.mean()
        scores.append(float((a * s).sum() / (a.norm() * s.norm()).clamp_min(1e-12)))
    best = max(range(len(scores)), key=scores.__getitem__)
    offset = 0.0
    if 0 < best < len(scores) - 1:
        left, mid, right = scores[best - 1], scores[best], scores[best + 1]
        curvature = left - 2 * mid + right
        if curvature < 0:
            offset = 0.5 * (left - right) / curvature
    return best - max_shift + offset


@torch.no_grad()
def sampler_shift(
    disnet: DISNet, left: Tensor, right: Tensor, fractions: Sequence[float], max_shift: int | None = None
) -> list[dict[str, float]]:
    """DISNet's measured shift for constant disparities, against the shift the bilinear sampler makes.

    For each disparity ``f`` (fraction of the width) every pixel of both views is given ``f``; the left
    view's reconstruction should then be its source (the right image) moved right by ``f·W`` px, the
    right view's its source moved left (`_row_shift`, averaged over the batch). A sampler that follows
    its input has ``shift_left ≈ +f·W`` and ``shift_right ≈ -f·W``.

    Returns:
        one ``{"disp_px", "shift_left_px", "shift_right_px"}`` per fraction.
    """
    b, _, _, w = left.shape
    max_shift = max_shift if max_shift is not None else round(max(fractions) * w) + 4
    source = torch.cat((right, left))
    to_left = torch.arange(2 * b, device=left.device) < b
    rows = []
    for f in fractions:
        disp = torch.full((2 * b, 1, *left.shape[-2:]), float(f), dtype=left.dtype, device=left.device)
        dis = disnet.sample(source, disp, to_left)[0]
        shifts = [_row_shift(dis[i], source[i], max_shift) for i in range(2 * b)]
        rows.append(
            {
                "disp_px": float(f) * w,
                "shift_left_px": sum(shifts[:b]) / b,
                "shift_right_px": sum(shifts[b:]) / b,
            }
        )
    return rows


class DisparityGradients(Callback):
    """Logs, every ``every_n_steps`` training steps, the RMS of two loss terms' gradients on DispNet's
    finest disparities and their cosine: ``grad/<a>_rms``, ``grad/<b>_rms``, ``grad/cos_<a>_<b>``.

    The gradients come from an extra forward of the step's batch (the weights as the step finds them),
    each term's weighted value differentiated with respect to ``disps[0]`` alone; the training step
    itself is untouched. With L1ap and L2ap: whether the deep sampler pushes the disparity the way the
    bilinear one does (cosine > 0) or only adds noise (≈ 0).

    Args:
        terms: the two term names of ``model.loss.terms`` to compare.
        every_n_steps: the interval; ``None`` = the trainer's ``log_every_n_steps``.
    """

    def __init__(self, terms: Sequence[str] = ("L1ap", "L2ap"), every_n_steps: int | None = None) -> None:
        if len(terms) != 2:
            raise ValueError(f"DisparityGradients compares two terms, got {list(terms)}")
        self.terms = tuple(str(t) for t in terms)
        self.every_n_steps = every_n_steps

    def on_train_batch_start(
        self, trainer: Trainer, pl_module: LightningModule, batch: Mapping[str, Any], batch_idx: int
    ) -> None:
        every = self.every_n_steps or max(1, int(getattr(trainer, "log_every_n_steps", 1)))
        # Lightning writes the values of step n when n + 1 is a multiple of log_every_n_steps.
        if (trainer.global_step + 1) % every:
            return
        with trainer.precision_plugin.forward_context():
            values = term_gradients(pl_module, batch, self.terms)
        pl_module.log_dict(
            {f"grad/{k}": v for k, v in values.items()},
            on_step=True,
            on_epoch=False,
            batch_size=batch["left"].shape[0],
        )


def term_gradients(
    model: LightningModule, batch: Mapping[str, Any], terms: Sequence[str]
) -> dict[str, Tensor]:
    """The RMS of two loss terms' weighted gradients on DispNet's finest disparities for ``batch``, and
    their cosine: ``{"<a>_rms", "<b>_rms", "cos_<a>_<b>"}`` (0-d tensors; the model's weights unchanged).

    Raises:
        KeyError: a term the model's ``model.loss.terms`` does not list.
    """
    loss_terms = getattr(model, "loss_terms", {})
    missing = [t for t in terms if t not in loss_terms]
    if missing:
        raise KeyError(f"model.loss.terms has no {missing} (it lists {list(loss_terms)})")
    with torch.enable_grad():
        inputs = model.loss_inputs(batch)  # type: ignore[operator]
        finest = inputs.disps[0]
        grads = []
        for name in terms:
            weight, term = loss_terms[name]
            (grad,) = torch.autograd.grad(weight * term(inputs), finest, retain_graph=True)
            grads.append(grad.float().flatten())
    a, b = terms
    return {
        f"{a}_rms": grads[0].square().mean().sqrt(),
        f"{b}_rms": grads[1].square().mean().sqrt(),
        f"cos_{a}_{b}": torch.nn.functional.cosine_similarity(grads[0], grads[1], dim=0),
    }
