"""The UnDEMoN 2.0 LightningModule: DispNet (+ DISNet) (+ PoseNet) trained with the paper's losses.

The model config (:class:`~undemon.config.ModelConfig`) decides which nets exist and lists the loss
terms (``model.loss.terms``, :mod:`undemon.terms`); a net that is off is not constructed, so it has no
parameters (nothing unused under DDP). The three ablations (``conf/model/*.yaml``):

====================  ==============================  ==================================================
``model``             nets                            loss terms
====================  ==============================  ==================================================
``d``                 DispNet                         L1ap + Lds + Llr
``d_dis``             DispNet, DISNet                 L1ap + L2ap + Lds + Llr
``d_dis_p``           DispNet, DISNet, PoseNet        L1ap + L2ap + L3ap + Lds + Llr
====================  ==============================  ==================================================

A training step builds the step's :class:`~undemon.terms.LossInputs` (DispNet's disparities; DISNet,
PoseNet and the warps on first use) and sums ``weight · term(inputs)`` over the listed terms; each
weighted term is logged as ``train/<name>``.

Optimisation: one Adam (β = (0.9, 0.99)) with one parameter group per existing net (per-net lr
multipliers), and a per-step LambdaLR that multiplies the lr by ``gamma`` (0.5) at each milestone
fraction (3/5, 4/5) of the total steps.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from typing import Any

import torch
from lightning.pytorch import LightningModule, Trainer
from torch import Tensor, nn

from undemon.config import (
    NETS,
    CameraInfo,
    DepthProtocolConfig,
    ModelConfig,
    dataclass_to_dict,
    to_dataclass,
    validate_model_config,
)
from undemon.errors import ConfigError, UndemonError
from undemon.eval.metrics import DepthMetrics
from undemon.eval.pose import PoseMetrics, window_from_sources, window_snippet
from undemon.geometry import disp_to_depth, pose_vec_to_mat, warp_horizontal
from undemon.inference import disparity_to_depth_at_gt, predict_disparity
from undemon.losses import sum_of_means
from undemon.nets import DISNet, DispNet, PoseNet, stereo_sample
from undemon.terms import LossInputs, Photometric, build_terms

log = logging.getLogger(__name__)

__all__ = ["NonFiniteLossError", "StepDecay", "UnDEMoN"]


def _plain(value: Any) -> Any:
    """A dataclass as a plain dict; mappings and DictConfigs pass through."""
    return dataclass_to_dict(value) if dataclasses.is_dataclass(value) else value


class NonFiniteLossError(UndemonError):
    """Training produced a non-finite total loss for ``model.nonfinite_patience`` steps in a row."""


class StepDecay:
    """LR factor of the paper's schedule: ``gamma ** (number of milestones <= step)``.

    A callable object (not a lambda) so that ``LambdaLR.state_dict()`` stores its plain ``__dict__``
    (milestones, gamma) in the checkpoint and a resumed run restores the same schedule.
    """

    def __init__(self, milestones: list[int], gamma: float) -> None:
        self.milestones = [int(m) for m in milestones]
        self.gamma = float(gamma)

    def __call__(self, step: int) -> float:
        return self.gamma ** sum(1 for m in self.milestones if step >= m)


def schedule_milestones(total_steps: int, fractions: list[float]) -> list[int]:
    """Optimizer-step indices at which the lr changes: ``round(fraction · total_steps)``."""
    return [round(f * total_steps) for f in fractions]


def build_disnet(cfg: ModelConfig) -> DISNet:
    """DISNet as ``model.disnet`` configures it (``disp_gain`` ``None`` = ``1 / max_disp``).

    Raises:
        ConfigError: naming ``model.disnet.residual`` or ``model.disnet.disp_gain`` for a value DISNet
            refuses.
    """
    dc = cfg.disnet
    gain = 1.0 / cfg.max_disp if dc.disp_gain is None else dc.disp_gain
    try:
        return DISNet(disp_gain=gain, mirror=dc.mirror, residual=dc.residual)
    except ValueError as err:
        key = "residual" if "residual" in str(err) else "disp_gain"
        raise ConfigError(f"model.disnet.{key}", str(err)) from None


class UnDEMoN(LightningModule):
    """DispNet (+ DISNet) (+ PoseNet) with the UnDEMoN 2.0 losses; see the module docstring.

    Args:
        model: which nets, loss weights and optimizer (a :class:`ModelConfig` or the equivalent plain
            mapping, as stored in the checkpoint's hyperparameters).
        height, width: network input size (multiples of 32; PoseNet's FC layer depends on it).
        num_frames: snippet length of the temporal data (``>= 2`` with PoseNet).
        camera: the training camera (normalised intrinsics + baseline), stored for prediction.
        data: the training data config as plain containers (stored only, for ``eval.py ckpt_path=C``
            without ``data=``; ``None`` when unknown).
        protocol: how validation and test score depth (crop, caps, scaling, flip post-processing: the
            ``eval`` keys that ``eval.py``'s eigen protocol reads too).

    Only plain containers go to ``save_hyperparameters``, so the checkpoint loads with
    ``torch.load(path, weights_only=True)`` and ``UnDEMoN.load_from_checkpoint(path)`` rebuilds the
    same nets.
    """

    def __init__(
        self,
        model: ModelConfig | Mapping[str, Any] | None = None,
        height: int = 256,
        width: int = 512,
        num_frames: int = 3,
        camera: CameraInfo | Mapping[str, Any] | None = None,
        data: Mapping[str, Any] | None = None,
        protocol: DepthProtocolConfig | Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        # Normalised through plain containers, so a config given as a dataclass and the same config read
        # back from a checkpoint compare equal (tuples become lists).
        cfg: ModelConfig = to_dataclass(_plain(model if model is not None else ModelConfig()), ModelConfig)
        cam: CameraInfo = to_dataclass(_plain(camera if camera is not None else CameraInfo()), CameraInfo)
        validate_model_config(cfg, height, width, num_frames)
        scoring: DepthProtocolConfig = to_dataclass(
            _plain(protocol if protocol is not None else DepthProtocolConfig()), DepthProtocolConfig, "eval"
        )
        scoring.validate()
        self.cfg = cfg
        self.camera = cam
        self.protocol = scoring
        self.save_hyperparameters(
            {
                "model": dataclass_to_dict(cfg),
                "height": int(height),
                "width": int(width),
                "num_frames": int(num_frames),
                "camera": dataclass_to_dict(cam),
                "data": None if data is None else dict(data),
                "protocol": dataclass_to_dict(scoring),
            }
        )
        self.dispnet = DispNet(max_disp=cfg.max_disp, init_disp=cfg.init_disp)
        # Off nets are not attributes at all (``hasattr(model, "disnet")`` is False).
        if "disnet" in cfg.nets:
            self.disnet = build_disnet(cfg)
        if "posenet" in cfg.nets:
            self.posenet = PoseNet(num_frames, height, width, pose_scale=cfg.pose_scale)
        #: ``{name: (weight, term)}`` of ``model.loss.terms``.
        self.loss_terms = build_terms(cfg.loss.terms, list(cfg.nets))
        lc, speed = cfg.loss, cfg.speed
        self.photometric = Photometric(
            lc.alpha,
            lc.charb_alpha,
            lc.charb_eps,
            compile=speed.compile_losses,
            compile_mode=speed.compile_mode,
        )
        if speed.channels_last:
            for net in self.nets().values():
                net.to(memory_format=torch.channels_last)
        if speed.compile_nets:
            for net in self.nets().values():
                net.compile(mode=speed.compile_mode)
        self.val_depth = DepthMetrics.of(scoring)
        self.test_depth = DepthMetrics.of(scoring)
        # Odometry data carries GT poses instead of depth: snippet ATE/RE of PoseNet's windows.
        self.val_pose = PoseMetrics()
        self.test_pose = PoseMetrics()
        self._nonfinite_in_row = 0

    # ------------------------------------------------------------------------------------- nets
    @property
    def has_disnet(self) -> bool:
        return "disnet" in self.cfg.nets

    @property
    def has_posenet(self) -> bool:
        return "posenet" in self.cfg.nets

    def nets(self) -> dict[str, nn.Module]:
        """The existing nets by name, in :data:`~undemon.config.NETS` order."""
        return {name: getattr(self, name) for name in NETS if name in self.cfg.nets}

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        """DispNet's multi-scale disparities ``(B,2,H/2^s,W/2^s)`` for ``image: B,3,H,W``, finest first."""
        return self.dispnet(image)

    # ----------------------------------------------------------------------------------- losses
    def _appearance(self, target: Tensor, estimate: Tensor) -> Tensor:
        """The shared appearance loss of ``target`` vs ``estimate`` (diagnostic curves)."""
        return sum_of_means(self.photometric.appearance(target, estimate))

    def loss_inputs(self, batch: Mapping[str, Any], num_scales: int | None = None) -> LossInputs:
        """The :class:`~undemon.terms.LossInputs` of ``batch`` (runs DispNet)."""
        scales = self.cfg.loss.num_scales if num_scales is None else num_scales
        return LossInputs(self.nets(), batch, scales, self.photometric)

    def compute_losses(self, batch: Mapping[str, Any]) -> tuple[Tensor, dict[str, Tensor]]:
        """Total loss and its (detached) parts for a training batch (design.md contract).

        Returns ``(total, logs)``; ``logs`` holds every term of ``model.loss.terms`` by name as its
        weighted contribution to ``total``, the terms' diagnostics (``recon_bis``, ``recon_dis``: the
        unweighted finest-scale appearance loss averaged over both views; the paper's Fig. 5 compares
        ``recon_bis`` of a ``model=d`` run with that of a ``model=d_dis`` run) and ``total``.
        """
        inputs = self.loss_inputs(batch)
        total = inputs.left.new_zeros(())
        logs: dict[str, Tensor] = {}
        for name, (weight, term) in self.loss_terms.items():
            value = weight * term(inputs)
            total = total + value
            logs[name] = value.detach()
        logs.update(inputs.records)
        logs["total"] = total.detach()
        return total, logs

    def _attached_trainer(self) -> Trainer | None:
        """The Trainer this module runs under, or ``None`` (a module used on its own, e.g. in tests)."""
        try:
            return self.trainer
        except RuntimeError:  # Lightning: "... is not attached to a `Trainer`"
            return None

    @torch.no_grad()
    def predict_source_transforms(self, batch: Mapping[str, Any]) -> Tensor:
        """PoseNet's ``T_{t→source_i}`` ``B,S,4,4`` in float64 for a batch with ``sources`` (no grad; for
        callbacks such as :class:`~undemon.callbacks.TrajectoryPlot`)."""
        return self._source_transforms(batch)

    def _source_transforms(self, batch: Mapping[str, Any]) -> Tensor:
        """PoseNet's ``T_{t→source_i}`` ``B,S,4,4`` in float64 (input ``[target, sources...]``)."""
        left, sources = batch["left"], batch["sources"]
        b, n_src = sources.shape[:2]
        poses = self.posenet(torch.cat((left, sources.flatten(1, 2)), dim=1)).to(torch.float64)
        return pose_vec_to_mat(poses.reshape(b * n_src, 6)).reshape(b, n_src, 4, 4)

    # --------------------------------------------------------------------------------- training
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor | None:
        total, logs = self.compute_losses(batch)
        # The one deliberate host sync of the step: skipping needs to know on the host.
        finite = bool(torch.isfinite(total))
        trainer = self._attached_trainer()
        if trainer is not None and trainer.world_size > 1:
            # All ranks must agree to skip, or DDP's gradient all-reduce would hang.
            finite = trainer.strategy.reduce_boolean_decision(finite, all=True)
        if not finite:
            self._nonfinite_in_row += 1
            indices = batch.get("index")
            indices = indices.tolist() if isinstance(indices, Tensor) else indices
            patience = self.cfg.nonfinite_patience
            log.warning(
                "non-finite training loss (%s) at step %d, batch %d (sample indices %s): step skipped "
                "(%d in a row, abort at %d)",
                total.item(),
                self.global_step,
                batch_idx,
                indices,
                self._nonfinite_in_row,
                patience,
            )
            if self._nonfinite_in_row >= patience:
                raise NonFiniteLossError(
                    f"the training loss was non-finite for {self._nonfinite_in_row} consecutive steps "
                    f"(last at step {self.global_step}, batch {batch_idx}, sample indices {indices}); "
                    "lower model.optim.lr or check the data (limit: model.nonfinite_patience)"
                )
            return None
        self._nonfinite_in_row = 0
        bsz = batch["left"].shape[0]
        total_log = logs.pop("total")
        self.log_dict(
            {f"train/{k}": v for k, v in logs.items()}, on_step=True, on_epoch=False, batch_size=bsz
        )
        self.log("train/total", total_log, on_step=True, on_epoch=False, prog_bar=True, batch_size=bsz)
        return total

    # ------------------------------------------------------------------------------- evaluation
    def _stereo_reconstructions(
        self, left: Tensor, right: Tensor, d0: Tensor
    ) -> tuple[Tensor, Tensor | None]:
        """Finest-scale BIS (and DISNet) reconstructions of both views, stacked [left; right]."""
        d_l, d_r = d0[:, 0:1], d0[:, 1:2]
        bis = warp_horizontal(torch.cat((right, left)), torch.cat((-d_l, d_r)))
        dis = stereo_sample(self.disnet, left, right, d_l, d_r)[0] if self.has_disnet else None
        return bis, dis

    def _eval_step(self, batch: Mapping[str, Any], stage: str) -> None:
        # Always in float32, whatever the trainer's precision: validation and test then give the numbers
        # eval.py gives for the same checkpoint (bf16 disparities differ by ~0.4 %).
        with torch.autocast(batch["left"].device.type, enabled=False):
            self._eval_step_fp32(batch, stage)

    def _eval_step_fp32(self, batch: Mapping[str, Any], stage: str) -> None:
        left, right = batch["left"], batch["right"]
        d0 = self.dispnet(left)[0]
        if "gt_depth" in batch:
            self._update_depth_metrics(batch, d0, getattr(self, f"{stage}_depth"))
        if "gt_poses" in batch and self.has_posenet:
            self._update_pose_metrics(batch, getattr(self, f"{stage}_pose"))
        bis, dis = self._stereo_reconstructions(left, right, d0)
        target = torch.cat((left, right))
        curves = {f"{stage}/recon_bis": self._appearance(target, bis)}
        if dis is not None:
            curves[f"{stage}/recon_dis"] = self._appearance(target, dis)
        self.log_dict(curves, on_step=False, on_epoch=True, sync_dist=True, batch_size=left.shape[0])

    def _update_depth_metrics(self, batch: Mapping[str, Any], d0: Tensor, metric: DepthMetrics) -> None:
        disp = predict_disparity(self.dispnet, batch["left"], self.protocol.post_process, disp=d0[:, 0])
        preds = []
        for i, gt in enumerate(batch["gt_depth"]):
            preds.append(
                disparity_to_depth_at_gt(
                    disp[i], tuple(gt.shape[-2:]), batch["gt_focal"][i], batch["baseline"][i]
                )
            )
        metric.update(preds, list(batch["gt_depth"]))

    def _update_pose_metrics(self, batch: Mapping[str, Any], metric: PoseMetrics) -> None:
        """Each sample's window as one snippet (eval.py's odometry protocol with ``snippet_length`` =
        the window length): PoseNet's ``T_{t→source}`` against ``gt_poses`` (``B,S,4,4``). Windows cut
        by a sequence end (a source filled, ``source_valid`` False) are not complete snippets and are
        left out (the dataset logs how many samples those are)."""
        pred = self._source_transforms(batch)
        gt = batch["gt_poses"]
        source_valid = batch.get("source_valid")
        if source_valid is not None:
            complete = source_valid.all(dim=1)
            pred, gt = pred[complete], gt[complete]
            if pred.shape[0] == 0:
                return
        num_frames = pred.shape[1] + 1
        metric.update(
            window_snippet(window_from_sources(gt, num_frames)),
            window_snippet(window_from_sources(pred, num_frames)),
        )

    def _log_eval_metrics(self, stage: str) -> None:
        # compute() reduces the metric states across DDP ranks; the values are then identical on every
        # rank, so logging them needs no further sync. A metric without updates (depth metrics on
        # odometry data, pose metrics on depth data) is not logged.
        for metric in (getattr(self, f"{stage}_depth"), getattr(self, f"{stage}_pose")):
            if metric.update_called:
                values = metric.compute()
                self.log_dict({f"{stage}/{k}": v for k, v in values.items()}, sync_dist=False)
            metric.reset()

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "val")

    def on_validation_epoch_end(self) -> None:
        self._log_eval_metrics("val")

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "test")

    def on_test_epoch_end(self) -> None:
        self._log_eval_metrics("test")

    def predict_step(self, batch: Mapping[str, Any] | Tensor, batch_idx: int = 0) -> dict[str, Tensor]:
        """Finest left disparity and metric depth; uses the batch's ``K``/``baseline`` if present,
        otherwise the training camera stored in the checkpoint."""
        image = batch["left"] if isinstance(batch, Mapping) else batch
        disp = self.dispnet(image)[0][:, 0:1]
        width = image.shape[-1]
        if isinstance(batch, Mapping) and "K" in batch:
            focal, baseline = batch["K"][:, 0, 0], batch["baseline"]
        else:
            focal, baseline = self.camera.fx * width, self.camera.baseline
        return {"disp": disp, "depth": disp_to_depth(disp, focal, baseline, width, zero_disparity="far")}

    @torch.no_grad()
    def reconstruct(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """Finest-scale views for image grids (no grad): targets, BIS (and DISNet) reconstructions of
        both views, both disparities ``B,1,H,W``, and, with PoseNet and a batch with ``sources``, the
        temporal target ``I_t`` and its reconstruction from ``I_{t+1}`` (invalid pixels zeroed)."""
        inputs = self.loss_inputs(batch, num_scales=1)
        left, right, b = inputs.left, inputs.right, inputs.batch_size
        d0, bis = inputs.disps[0], inputs.bis(0)
        out = {
            "target_left": left,
            "target_right": right,
            "bis_left": bis[:b],
            "bis_right": bis[b:],
            "disp_left": d0[:, 0:1],
            "disp_right": d0[:, 1:2],
        }
        if self.has_disnet:
            dis = inputs.dis(0)
            out["dis_left"], out["dis_right"] = dis[:b], dis[b:]
        if self.has_posenet and batch.get("sources") is not None and "K" in batch:
            warped, valid = inputs.temporal(0, only=inputs.next_source())
            out["temporal_target"] = left
            out["temporal_recon"] = warped[:, 0] * valid[:, 0]
        return out

    # -------------------------------------------------------------------------------- optimizer
    def total_steps(self) -> int:
        """Optimizer steps the lr milestones refer to (``optim.total_steps`` > ``trainer.max_steps`` >
        Lightning's estimate)."""
        if self.cfg.optim.total_steps is not None:
            return int(self.cfg.optim.total_steps)
        trainer = self._attached_trainer()
        if trainer is None:
            raise UndemonError("set model.optim.total_steps to build the lr schedule without a Trainer")
        if trainer.max_steps is not None and trainer.max_steps > 0:
            return int(trainer.max_steps)
        estimate = trainer.estimated_stepping_batches
        if not math.isfinite(estimate):
            raise UndemonError(
                "cannot derive the lr schedule: set trainer.max_steps or model.optim.total_steps"
            )
        return int(estimate)

    # Key of the non-finite streak in the checkpoint: a run resumed in the middle of a streak keeps
    # counting towards ``nonfinite_patience`` instead of starting again at 0.
    _NONFINITE_KEY = "undemon_nonfinite_in_row"

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[self._NONFINITE_KEY] = int(self._nonfinite_in_row)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # Checkpoints written before the streak was saved have no key: no streak.
        self._nonfinite_in_row = int(checkpoint.get(self._NONFINITE_KEY, 0))

    def configure_optimizers(self) -> dict[str, Any]:
        oc = self.cfg.optim
        groups = [
            {"params": list(net.parameters()), "lr": oc.lr * getattr(oc.lr_mult, name), "name": name}
            for name, net in self.nets().items()
        ]
        optimizer = torch.optim.Adam(
            groups, lr=oc.lr, betas=tuple(oc.betas), eps=oc.eps, weight_decay=oc.weight_decay, fused=oc.fused
        )
        milestones = schedule_milestones(self.total_steps(), list(oc.milestones))
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, StepDecay(milestones, oc.gamma))
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step", "frequency": 1, "name": "lr"},
        }
