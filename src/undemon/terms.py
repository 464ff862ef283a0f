"""The loss terms of a training step: named callables the model config lists (``model.loss.terms``).

A term is built from a ``_target_`` node of ``model.loss.terms`` (:func:`build_terms`); the node's key is
its name (its TensorBoard tag ``train/<name>`` logs ``weight · term``), its ``weight`` key the factor
the model multiplies it by, and its other keys the term's arguments, which have no defaults here: the
YAML that lists a term states every setting it runs with (``conf/model/*.yaml``). A term is called
with the step's :class:`LossInputs` and returns its unweighted scalar; the paper's terms compute
per-pixel :class:`~undemon.losses.LossMap` maps at each scale (`LossTerm.maps`) and reduce them
(`LossTerm.reduce`), so a researcher's term can reuse the maps and change the reduction
(docs/extending.md).

====================  ==========================================================  ================
term (shipped name)   what it compares                                            needs
====================  ==========================================================  ================
``L1ap``              both views with their bilinear-sampler (BIS) reconstruction  DispNet
``L2ap``              both views with DISNet's reconstruction                      DISNet
``L3ap``              ``I_t`` with its reconstruction from the snippet's sources   PoseNet
``Lds``               edge-aware smoothness of both disparities, ``1/2^s`` scale   DispNet
``Llr``               left-right disparity consistency                             DispNet
====================  ==========================================================  ================

Every term sums its scales (``model.loss.num_scales``); the targets are the area-downsampled image
pyramid. Stereo terms compare both views at once, stacked along the batch (rows ``[0, B)`` left,
``[B, 2B)`` right), and, as each map's reduction is a mean over both, take twice it: the paper's sum
``L^l + L^r``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from undemon.errors import ConfigError
from undemon.geometry import (
    disp_to_depth,
    image_pyramid,
    in_view_mask,
    inverse_warp,
    pose_vec_to_mat,
    pyramid_intrinsics,
    warp_horizontal,
)
from undemon.losses import (
    LossMap,
    appearance_maps,
    lr_consistency_maps,
    smoothness_maps,
    smoothness_weight,
    sum_of_means,
)
from undemon.nets.disnet import stereo_sample

__all__ = [
    "L3AP_FORMS",
    "BilinearStereoAppearance",
    "DISNetAppearance",
    "EdgeAwareSmoothness",
    "LeftRightConsistency",
    "LossInputs",
    "LossTerm",
    "Photometric",
    "TemporalAppearance",
    "build_terms",
]

#: The forms of :class:`TemporalAppearance` (``form``).
L3AP_FORMS: tuple[str, ...] = ("paper", "all_sources_masked")


class Photometric:
    """The appearance and smoothness map functions with the model's shared settings (``model.loss``:
    ``alpha``, ``charb_alpha``, ``charb_eps``), optionally ``torch.compile``-d (``speed.compile_losses``:
    it fuses their chains of elementwise SSIM/Charbonnier operations; the warps stay eager, inductor
    decomposes ``grid_sample`` into gathers and falls back to the eager backward)."""

    def __init__(
        self,
        alpha: float,
        charb_alpha: float,
        charb_eps: float,
        compile: bool = False,
        compile_mode: str | None = None,
    ) -> None:
        self.alpha, self.charb_alpha, self.charb_eps = alpha, charb_alpha, charb_eps
        appearance: Callable[..., tuple[LossMap, LossMap]] = appearance_maps
        smoothness: Callable[..., tuple[LossMap, LossMap]] = smoothness_maps
        if compile:
            # Dynamic shapes: one graph serves every scale and batch size instead of a recompile each.
            appearance = torch.compile(appearance, dynamic=True, mode=compile_mode)
            smoothness = torch.compile(smoothness, dynamic=True, mode=compile_mode)
        self._appearance, self._smoothness = appearance, smoothness

    def appearance(
        self, target: Tensor, estimate: Tensor, mask: Tensor | None = None
    ) -> tuple[LossMap, LossMap]:
        """`~undemon.losses.appearance_maps` ``(ssim, l1)`` of ``target`` vs ``estimate`` (``B,3,H,W``)."""
        return self._appearance(target, estimate, self.alpha, self.charb_alpha, self.charb_eps, mask)

    def smoothness(self, disp: Tensor, image: Tensor) -> tuple[LossMap, LossMap]:
        """`~undemon.losses.smoothness_maps` ``(x, y)`` of ``disp: B,1,H,W`` weighted by ``image``."""
        return self._smoothness(disp, image, self.charb_alpha, self.charb_eps)


class LossInputs:
    """What one training step's nets predict, and the warps the terms share, each computed once.

    DispNet runs when this is built; DISNet, PoseNet and every warp run the first time a term asks for
    them (a term nobody lists costs nothing).

    Args:
        nets: the model's nets by name (``dispnet`` and, when the model has them, ``disnet``, ``posenet``).
        batch: the training batch (docs/design.md): ``left``, ``right`` ``B,3,H,W``, and for the temporal
            term ``sources`` ``B,S,3,H,W``, ``K`` ``B,3,3``, ``baseline`` ``B`` (``source_valid`` ``B,S``
            optional).
        num_scales: scales every term sums (1..4).
        photometric: the shared map functions.
    """

    def __init__(
        self,
        nets: Mapping[str, nn.Module],
        batch: Mapping[str, Any],
        num_scales: int,
        photometric: Photometric,
    ) -> None:
        self.nets, self.batch, self.num_scales, self.photometric = nets, batch, num_scales, photometric
        self.left: Tensor = batch["left"]
        self.right: Tensor = batch["right"]
        self.batch_size = self.left.shape[0]
        # Net outputs in the images' dtype: under bf16 autocast they come out in bfloat16, whose 8-bit
        # mantissa would ruin the losses (SSIM's E[x²] - μ² cancels to noise next to C1 = 1e-4).
        #: DispNet's ``B,2,H/2^s,W/2^s`` disparities (channel 0 = ``d_l``, 1 = ``d_r``), finest first.
        self.disps: list[Tensor] = [d.to(self.left.dtype) for d in nets["dispnet"](self.left)[:num_scales]]
        #: Targets of both views, ``2B,3,h,w`` per scale: rows ``[0, B)`` left, ``[B, 2B)`` right.
        self.targets: list[Tensor] = image_pyramid(torch.cat((self.left, self.right)), num_scales)
        #: Diagnostics the terms report (e.g. ``recon_bis``), logged beside them as ``train/<key>``.
        self.records: dict[str, Tensor] = {}
        self._cache: dict[Any, Any] = {}

    def _cached(self, key: Any, compute: Callable[[], Any]) -> Any:
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def stereo_shift(self, scale: int) -> Tensor:
        """``2B,1,h,w`` ``[-d_l; +d_r]``: the signed disparity mapping each view's opposite image onto it."""
        d = self.disps[scale]
        return torch.cat((-d[:, 0:1], d[:, 1:2]))

    def bis(self, scale: int) -> Tensor:
        """The bilinear-sampler reconstructions ``[I'_l; I'_r]`` ``2B,3,h,w``: ``I'_l = warp(I_r, -d_l)``,
        ``I'_r = warp(I_l, +d_r)``, in one warp call."""

        def compute() -> Tensor:
            target, b = self.targets[scale], self.batch_size
            return warp_horizontal(torch.cat((target[b:], target[:b])), self.stereo_shift(scale))

        return self._cached(("bis", scale), compute)

    def dis(self, scale: int, detach_disparity: bool = False) -> Tensor:
        """DISNet's reconstructions ``[I''_l; I''_r]`` ``2B,3,h,w`` at ``scale``
        (`~undemon.nets.disnet.stereo_sample`: ``I''_l`` from ``(I_r, d_l)``, ``I''_r`` from ``(I_l, d_r)``)
        with DispNet's finest disparities (one DISNet pass serves every scale), detached from DispNet's
        graph with ``detach_disparity``."""

        def compute() -> list[Tensor]:
            d0 = self.disps[0].detach() if detach_disparity else self.disps[0]
            outputs = stereo_sample(self.nets["disnet"], self.left, self.right, d0[:, 0:1], d0[:, 1:2])
            return [o.to(self.left.dtype) for o in outputs]

        return self._cached(("dis", detach_disparity), compute)[scale]

    def source_transforms(self) -> Tensor:
        """PoseNet's ``T_{t→source_i}`` ``B,S,4,4`` for the batch's snippet (input ``[target, sources…]``)."""

        def compute() -> Tensor:
            sources = self.batch["sources"]
            b, n_src = sources.shape[:2]
            poses = self.nets["posenet"](torch.cat((self.left, sources.flatten(1, 2)), dim=1))
            return pose_vec_to_mat(poses.to(self.left.dtype).reshape(b * n_src, 6)).reshape(b, n_src, 4, 4)

        return self._cached("poses", compute)

    def next_source(self) -> int:
        """Index of ``I_{t+1}`` among the batch's sources (ordered ``t-k … t-1, t+1 … t+k`` or ``t+1``)."""
        return self.batch["sources"].shape[1] // 2

    def temporal(self, scale: int, only: int | None = None) -> tuple[Tensor, Tensor]:
        """``I_t`` reconstructed from each source (or source ``only``) at ``scale`` by `inverse_warp` with
        metric depth ``fx·B/(d_l·W)`` from the left disparity, PoseNet's transforms and the batch's ``K``
        scaled to the level.

        Returns:
            ``(warped, valid)``: ``B,S,3,h,w`` and ``B,S,1,h,w`` (``S = 1`` with ``only``).
        """

        def pyramids() -> tuple[list[Tensor], list[Tensor]]:
            sources = self.batch["sources"]
            if only is not None:
                sources = sources[:, only : only + 1]
            return (
                image_pyramid(sources.flatten(0, 1), self.num_scales),
                pyramid_intrinsics(self.batch["K"].to(self.left.dtype), self.num_scales),
            )

        def compute() -> tuple[Tensor, Tensor]:
            transforms = self.source_transforms()
            if only is not None:
                transforms = transforms[:, only : only + 1]
            b, n_src = transforms.shape[:2]
            source_pyramid, k_pyramid = self._cached(("source_pyramid", only), pyramids)
            source, k_s = source_pyramid[scale], k_pyramid[scale]
            disp = self.disps[scale][:, 0:1]
            baseline = self.batch["baseline"].to(self.left.dtype)
            depth = disp_to_depth(disp, k_s[:, 0, 0], baseline, disp.shape[-1], zero_disparity="far")
            warped, valid = inverse_warp(
                source,
                depth.repeat_interleave(n_src, dim=0),
                transforms.flatten(0, 1),
                k_s.repeat_interleave(n_src, dim=0),
            )
            return warped.unflatten(0, (b, n_src)), valid.unflatten(0, (b, n_src))

        return self._cached(("temporal", scale, only), compute)


class LossTerm:
    """A loss term of the paper's form: per-pixel maps at each scale, reduced, weighted per scale, summed.

    Subclasses implement `maps`; `reduce` (default: the sum of the maps' means) and `scale_weight`
    (default 1) may be overridden. ``needs`` names the nets beyond DispNet the term uses (checked against
    ``model.nets``); ``finest_record`` names a diagnostic logged with the reduced finest-scale value.
    """

    needs: ClassVar[tuple[str, ...]] = ()
    finest_record: ClassVar[str | None] = None

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        raise NotImplementedError

    def reduce(self, maps: tuple[LossMap, ...], scale: int) -> Tensor:
        return sum_of_means(maps)

    def scale_weight(self, scale: int) -> float:
        return 1.0

    def __call__(self, inputs: LossInputs) -> Tensor:
        total = inputs.left.new_zeros(())
        for s in range(inputs.num_scales):
            value = self.reduce(self.maps(inputs, s), s)
            if s == 0 and self.finest_record is not None:
                inputs.records[self.finest_record] = value.detach()
            total = total + self.scale_weight(s) * value
        return total


#: Stereo terms stack both views: twice the mean over both is the paper's sum of the two views' means.
_BOTH_VIEWS = 2.0


class BilinearStereoAppearance(LossTerm):
    """L1ap: each view against its bilinear-sampler reconstruction from the other view.

    Args:
        mask_out_of_view: leave out the pixels whose match lies outside the other view (the left image's
            left strip of width ``d_l·W``, the right image's right strip), found with the disparity
            detached. The paper (like monodepth) averages over every pixel; those pixels can only be
            matched against the sampler's zero padding, which drags their disparity towards 0.
    """

    finest_record = "recon_bis"

    def __init__(self, mask_out_of_view: bool) -> None:
        self.mask_out_of_view = bool(mask_out_of_view)

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        mask = in_view_mask(inputs.stereo_shift(scale).detach()) if self.mask_out_of_view else None
        return inputs.photometric.appearance(inputs.targets[scale], inputs.bis(scale), mask)

    def scale_weight(self, scale: int) -> float:
        return _BOTH_VIEWS


class DISNetAppearance(LossTerm):
    """L2ap: each view against DISNet's reconstruction of it (the 4 outputs vs the target pyramid).
    Gradients reach DispNet through DISNet's disparity channel.

    Args:
        detach_disparity: DISNet trains on DispNet's disparity without passing L2ap's gradient back to
            DispNet (a control: DispNet then learns from the other terms alone).
    """

    needs = ("disnet",)
    finest_record = "recon_dis"

    def __init__(self, detach_disparity: bool) -> None:
        self.detach_disparity = bool(detach_disparity)

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        return inputs.photometric.appearance(inputs.targets[scale], inputs.dis(scale, self.detach_disparity))

    def scale_weight(self, scale: int) -> float:
        return _BOTH_VIEWS


class TemporalAppearance(LossTerm):
    """L3ap: ``I_t`` against its reconstructions from the snippet's sources (`LossInputs.temporal`).

    Args:
        form: ``paper``: the paper's equation, the one source ``I_{t+1}``, every pixel averaged (no
            validity mask). ``all_sources_masked``: every source (``t-1`` and ``t+1`` for 3 frames),
            each averaged over the pixels whose warp lands inside the source image, the terms summed.
            Either way a source filled at a drive end (the batch's ``source_valid`` False) adds nothing.
    """

    needs = ("posenet",)

    def __init__(self, form: str) -> None:
        if form not in L3AP_FORMS:
            raise ValueError(f"form must be one of {L3AP_FORMS}, got {form!r}")
        self.form = form

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        paper = self.form == "paper"
        only = inputs.next_source() if paper else None
        warped, valid = inputs.temporal(scale, only)
        b, n_src = warped.shape[:2]
        # B,S: False where the dataset filled a source at a drive end (stereo folders have no such key).
        source_valid = inputs.batch.get("source_valid")
        if source_valid is not None and only is not None:
            source_valid = source_valid[:, only : only + 1]
        target = inputs.targets[scale][: inputs.batch_size]
        maps: list[LossMap] = []
        for i in range(n_src):
            pair = inputs.photometric.appearance(target, warped[:, i], None if paper else valid[:, i])
            if source_valid is not None:
                # A per-sample 0/1 weight on both maps (constant over a sample's pixels, so it passes
                # SSIM's 3x3 erosion unchanged): with every source real, the masked mean is the plain one.
                keep = source_valid[:, i].to(warped.dtype).view(b, 1, 1, 1)
                maps.extend(m.masked(keep) for m in pair)
            else:
                maps.extend(pair)
        return tuple(maps)


class EdgeAwareSmoothness(LossTerm):
    """Lds: edge-aware smoothness of ``d_l`` and ``d_r`` (each weighted by its own image), scale ``s``
    weighted ``1/2^s`` (the paper's ``λ_ds/2^s`` with the term's weight as ``λ_ds``)."""

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        d = inputs.disps[scale]
        return inputs.photometric.smoothness(torch.cat((d[:, 0:1], d[:, 1:2])), inputs.targets[scale])

    def scale_weight(self, scale: int) -> float:
        return _BOTH_VIEWS * smoothness_weight(scale, 1.0)


class LeftRightConsistency(LossTerm):
    """Llr: ``|d_l - d_{r→l}| + |d_r - d_{l→r}|`` (`~undemon.losses.lr_consistency_maps`).

    Args:
        padding_mode: how the disparity warp reads beyond the image (``border``: a consistent pair costs
            exactly 0; ``zeros``: monodepth's behaviour).
    """

    def __init__(self, padding_mode: str) -> None:
        if padding_mode not in ("border", "zeros"):
            raise ValueError(f"padding_mode must be 'border' or 'zeros', got {padding_mode!r}")
        self.padding_mode = padding_mode

    def maps(self, inputs: LossInputs, scale: int) -> tuple[LossMap, ...]:
        d = inputs.disps[scale]
        return (lr_consistency_maps(d[:, 0:1], d[:, 1:2], self.padding_mode),)  # type: ignore[arg-type]

    def scale_weight(self, scale: int) -> float:
        return _BOTH_VIEWS


#: Term keys the model reads itself (the others are the term's own arguments).
WEIGHT_KEY = "weight"


def build_terms(
    nodes: Mapping[str, Any], nets: list[str], prefix: str = "model.loss.terms"
) -> dict[str, tuple[float, Callable[[LossInputs], Tensor]]]:
    """``{name: (weight, term)}`` from ``model.loss.terms`` (``name: {_target_: ..., weight: w, ...}``).

    Raises:
        ConfigError: naming ``<prefix>.<name>`` (or its key) for a node without ``_target_`` or
            ``weight``, a negative weight, a target that cannot be built, a term that needs a net the
            model lacks; naming ``model.nets`` for a net no term uses (its parameters would get no
            gradient, and DDP refuses unused parameters).
    """
    import hydra  # here: the schema module and composing a config do not need it

    if not nodes:
        raise ConfigError(prefix, "no loss terms listed (conf/model/*.yaml lists the paper's)")
    terms: dict[str, tuple[float, Callable[[LossInputs], Tensor]]] = {}
    used: set[str] = set()
    for name, node in nodes.items():
        key = f"{prefix}.{name}"
        if not isinstance(node, Mapping) or not isinstance(node.get("_target_"), str):
            raise ConfigError(key, f"expected a node with a _target_ and a weight, got {node!r}")
        if WEIGHT_KEY not in node:
            raise ConfigError(f"{key}.{WEIGHT_KEY}", "missing: every term states its weight")
        weight = node[WEIGHT_KEY]
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or weight < 0:
            raise ConfigError(f"{key}.{WEIGHT_KEY}", f"a number >= 0 expected, got {weight!r}")
        arguments = {k: v for k, v in node.items() if k != WEIGHT_KEY}
        try:
            term = hydra.utils.instantiate(arguments)
        except Exception as err:
            cause = err.__cause__ or err
            raise ConfigError(key, f"cannot build {node['_target_']}: {str(cause).splitlines()[0]}") from None
        if not callable(term):
            raise ConfigError(key, f"{node['_target_']} built {type(term).__name__}, not a callable term")
        for net in getattr(term, "needs", ()):
            if net not in nets:
                raise ConfigError(key, f"needs the net '{net}', which model.nets ({nets}) does not list")
            used.add(net)
        terms[str(name)] = (float(weight), term)
    for net in nets:
        if net != "dispnet" and net not in used:
            raise ConfigError("model.nets", f"lists '{net}' but no term in {prefix} uses it")
    return terms
