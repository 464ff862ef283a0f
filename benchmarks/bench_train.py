"""Training-step cost of ``d``, ``d_dis``, ``d_dis_p`` against the bare networks, plus loss prototypes.

What is measured (``train`` section of ``benchmarks/results.json``):

* **full step**: the real Lightning loop — ``Trainer.fit`` of :class:`undemon.model.UnDEMoN` with the
  real :class:`~undemon.data.datamodule.KittiDataModule` hooks, so every step includes the batch
  transfer, the on-device augmentation (``on_after_batch_transfer``), ``training_step`` (all losses and
  warps, the non-finite check, ``self.log_dict``), backward, Adam, the lr scheduler and the loop's own
  bookkeeping. The Trainer has the recipe's TensorBoard logger (in a temp dir, ``log_every_n_steps``
  of the recipe) but no checkpointing, progress bar, model summary or validation. The batch is a real
  un-augmented training batch of the synthetic world, decoded once and fed from memory, so the figure
  is the step alone; the loader is measured by ``bench_loader.py`` (and ``loader=real`` here runs the
  same loop with the real DataLoader to show the end-to-end effect).
* **bare**: the same nets' forward + backward with a trivial loss (sum of the output means), on inputs
  of the same shapes (DispNet ``B,3,H,W``, DISNet ``2B,4,H,W`` with DispNet's disparity as its 4th
  channel, as in the model, PoseNet ``B,3n,H,W``), timed inside the same process right after every
  full step (a callback), so each full/bare pair sees the same machine load. ``optimizer``: one Adam
  step over parameters of the same shapes, timed the same way.
* ``overhead = median(full) / median(bare)`` — the issue's "full step ≤ 1.25x bare forward+backward".
  ``overhead_vs_bare_plus_adam`` also counts the optimizer step as unavoidable work.

Prototypes (``prototypes`` section, each checked numerically against the project's function): SSIM
with ``avg_pool2d`` window means (the formulation before ``box_mean3x3``), eager and compiled; the
appearance loss compiled (``model.speed.compile_losses``); the row warp via a 1-D gather and
compiled.

    python benchmarks/bench_train.py [--quick] [--models d,d_dis,d_dis_p] [--json out.json]
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

MODELS = ("d", "d_dis", "d_dis_p")
#: The default synthetic recipe (conf/experiment/synthetic.yaml) trains at 64x128 with batch 8; the
#: paper trains at 256x512.
DEFAULT_SIZE = (64, 128)
PAPER_SIZE = (256, 512)


# ------------------------------------------------------------------------------------------ config
def compose_config(overrides: list[str]) -> Any:
    """The composed ``train`` config (Hydra compose API) with ``overrides``, as ``python train.py``
    would see it (``experiment=synthetic`` is the default recipe)."""
    from hydra import compose, initialize_config_dir

    from undemon.config import register_configs

    register_configs()

    with initialize_config_dir(config_dir=str(bc.REPO_ROOT / "conf"), version_base="1.3"):
        return compose("train", overrides=[f"paths.root_dir={bc.REPO_ROOT}", *overrides])


def data_config(
    preset: str,
    height: int,
    width: int,
    batch_size: int,
    model: str = "d_dis_p",
    extra: list[str] | None = None,
) -> tuple[Any, Any, Any]:
    """``(DataConfig, ModelConfig, composed cfg)`` of the recipe at the given size, reading the benchmark
    world of ``preset``."""
    from undemon.config import DataConfig, ModelConfig, to_dataclass

    root = bc.synthetic_root(preset)
    cfg = compose_config(
        [
            f"model={model}",
            f"data.root={root}",
            f"data.synthetic.preset={preset}",
            f"data.height={height}",
            f"data.width={width}",
            f"data.batch_size={batch_size}",
            *(extra or []),
        ]
    )
    return to_dataclass(cfg.data, DataConfig), to_dataclass(cfg.model, ModelConfig), cfg


def first_batch(data_cfg: Any) -> dict[str, Any]:
    """The first ``batch_size`` training samples, collated, not augmented (CPU).

    Samples repeat cyclically when the split is shorter than the batch (the ``tiny`` world used by the
    smoke and GPU runs has 4 training samples); the datamodule is built with batch 1 for that reason.
    """
    import dataclasses

    from undemon.data.datamodule import KittiDataModule
    from undemon.data.datasets import collate

    dm = KittiDataModule(dataclasses.replace(data_cfg, batch_size=1))
    dm.setup("fit")
    dataset = dm.datasets["train"]
    return collate([dataset[i % len(dataset)] for i in range(data_cfg.batch_size)])


# -------------------------------------------------------------------------------------- bare nets
class RepeatBatch:
    """An iterable yielding the same batch ``length`` times (a plain list would be taken by Lightning
    for a collection of dataloaders)."""

    def __init__(self, batch: dict[str, Any], length: int) -> None:
        self.batch = batch
        self.length = length

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Any:
        return (self.batch for _ in range(self.length))


def bare_inputs(model: Any, batch: dict[str, Any]) -> dict[str, Any]:
    """Inputs of the nets' bare forward, shaped as in ``UnDEMoN.compute_losses``: DispNet's left image,
    DISNet's images (``[right; left]``, its disparity channel comes from DispNet in `bare_step`) and
    PoseNet's snippet."""
    import torch

    left, right = batch["left"], batch["right"]
    inputs: dict[str, Any] = {"dispnet": left}
    if model.has_disnet:
        inputs["disnet"] = torch.cat((right, left))
    if model.has_posenet:
        inputs["posenet"] = torch.cat((left, batch["sources"].flatten(1, 2)), dim=1)
    return inputs


def bare_step(model: Any, inputs: dict[str, Any], autocast_dtype: Any = None) -> None:
    """Forward + backward of every net with a trivial loss (the sum of the output means), then drop the
    gradients.

    The nets are wired as in the model: DISNet's disparity channel is DispNet's finest ``[d_l; d_r]``,
    so the backward runs through DISNet's input into DispNet as the full step's does; that is network
    work, not loss overhead. ``autocast_dtype`` (e.g. ``torch.bfloat16``) runs the forward under
    autocast, as the Trainer's ``bf16-mixed`` precision does for the full step, so the two stay
    comparable.
    """
    import contextlib

    import torch

    device_type = next(model.parameters()).device.type
    autocast = (
        torch.autocast(device_type, dtype=autocast_dtype)
        if autocast_dtype is not None
        else contextlib.nullcontext()
    )
    with torch.enable_grad(), autocast:
        outputs = list(model.dispnet(inputs["dispnet"]))
        if model.has_disnet:
            d0 = outputs[0].to(inputs["disnet"].dtype)
            disp = torch.cat((d0[:, 0:1], d0[:, 1:2]))  # d_l with the right image, d_r with the left
            outputs += model.disnet(torch.cat((inputs["disnet"], disp), 1))
        if model.has_posenet:
            outputs.append(model.posenet(inputs["posenet"]))
        loss = sum(o.float().mean() for o in outputs)
        loss.backward()  # type: ignore[union-attr]
    for p in model.parameters():
        p.grad = None


def make_shadow_adam(model: Any) -> Any:
    """An Adam over fresh tensors shaped like the model's parameters, with gradients, so its step costs
    what the real one costs without touching the weights being trained."""
    import torch

    params = [torch.zeros_like(p, requires_grad=True) for p in model.parameters()]
    for p in params:
        p.grad = torch.randn_like(p) * 1e-3
    cfg = model.cfg.optim
    return torch.optim.Adam(params, lr=cfg.lr, betas=tuple(cfg.betas), eps=cfg.eps, fused=cfg.fused)


# ------------------------------------------------------------------------------------ train case
def train_case(
    model_name: str,
    height: int,
    width: int,
    batch_size: int,
    steps: int,
    warmup: int,
    preset: str = "default",
    loader: str = "cached",
    channels_last: bool = False,
    precision: str = "32-true",
    threads: int | None = None,
    accelerator: str = "cpu",
    compile_nets: bool = False,
    compile_losses: bool = False,
    fused_adam: bool | None = None,
    pooled_ssim_patch: bool = False,
) -> dict[str, Any]:
    """Full steps (Trainer) interleaved with bare forward+backward steps; one spawned child runs this.

    ``loader="cached"`` feeds one decoded batch from memory; ``"real"`` uses the datamodule's real
    DataLoader (workers decode PNGs while the step runs), bare steps are then skipped.
    ``channels_last``, ``compile_nets``, ``compile_losses`` (``model.speed.*``), ``fused_adam``
    (``model.optim.fused``) and ``precision`` (a Lightning precision string) are the switches the issue
    asks about, set through the model config as a user would; ``accelerator="gpu"`` runs
    on the first CUDA device (``benchmarks/bench_gpu.py``). ``pooled_ssim_patch`` swaps
    ``undemon.losses.ssim`` for :func:`pooled_ssim` in this process, to measure that alternative end to
    end.
    """
    import torch
    from lightning.pytorch import Callback, Trainer, seed_everything
    from lightning.pytorch.loggers import TensorBoardLogger

    from undemon.data.datamodule import KittiDataModule
    from undemon.model import UnDEMoN

    if threads:
        torch.set_num_threads(threads)
    if pooled_ssim_patch:
        import functools

        import undemon.losses

        # appearance_loss looks the name up at call time; the original is bound before the swap.
        undemon.losses.ssim = functools.partial(undemon.losses.ssim, window_mean=avg_pool3x3)
    warnings.filterwarnings("ignore")  # Lightning's "few workers" / "no val" advice is not the point here
    seed_everything(0, workers=True)
    data_cfg, model_cfg, cfg = data_config(preset, height, width, batch_size, model_name)
    model_cfg.speed.channels_last = channels_last
    model_cfg.speed.compile_nets = compile_nets
    model_cfg.speed.compile_losses = compile_losses
    if fused_adam is not None:  # None: the recipe's own setting
        model_cfg.optim.fused = fused_adam
    batch = first_batch(data_cfg)
    rss_data = bc.peak_rss_mb()
    model = UnDEMoN(model=model_cfg, height=height, width=width, num_frames=data_cfg.num_frames)
    on_gpu = accelerator == "gpu"
    device = torch.device("cuda" if on_gpu else "cpu")
    model = model.to(device)
    autocast_dtype = torch.bfloat16 if precision.startswith("bf16") else None
    autocast_dtype = torch.float16 if precision.startswith("16") else autocast_dtype
    total_steps = warmup + steps

    def sync() -> None:
        if on_gpu:
            torch.cuda.synchronize()

    class CachedBatchModule(KittiDataModule):
        """The real datamodule (its augmentation hook included) fed one decoded batch from memory."""

        def prepare_data(self) -> None:
            pass

        def setup(self, stage: str | None = None) -> None:
            if loader == "real":
                super().setup(stage)

        def train_dataloader(self) -> Any:
            if loader == "real":
                return super().train_dataloader()
            return RepeatBatch(batch, total_steps + 1)

        def val_dataloader(self) -> Any:
            return []

    inputs = bare_inputs(model, {k: v.to(device) if hasattr(v, "to") else v for k, v in batch.items()})
    shadow = make_shadow_adam(model)
    # Bare-only peak first: ru_maxrss only grows, so measuring bare before the first full step
    # separates the two peaks.
    if on_gpu:
        torch.cuda.reset_peak_memory_stats()
    bare_step(model, inputs, autocast_dtype)
    sync()
    rss_bare = bc.peak_rss_mb()
    gpu_bare = torch.cuda.max_memory_allocated() / 2**20 if on_gpu else None
    if on_gpu:
        torch.cuda.reset_peak_memory_stats()

    class Interleave(Callback):
        """Times each full iteration (batch end to batch end, excluding the bare/optimizer probes)."""

        def __init__(self) -> None:
            self.full: list[float] = []
            self.bare: list[float] = []
            self.adam: list[float] = []
            self.resumed: float | None = None
            self.started: float | None = None
            self.first_step: float | None = None

        def on_train_start(self, trainer: Any, pl_module: Any) -> None:
            self.started = time.perf_counter()

        def on_train_batch_end(self, trainer: Any, pl_module: Any, outputs: Any, b: Any, idx: int) -> None:
            sync()
            now = time.perf_counter()
            if self.resumed is not None:
                self.full.append(now - self.resumed)
            elif self.started is not None:
                self.first_step = now - self.started  # includes torch.compile's compilation
            if loader == "cached":
                t0 = time.perf_counter()
                bare_step(pl_module, bare_inputs(pl_module, b), autocast_dtype)
                sync()
                t1 = time.perf_counter()
                shadow.step()
                sync()
                t2 = time.perf_counter()
                self.bare.append(t1 - t0)
                self.adam.append(t2 - t1)
            self.resumed = time.perf_counter()

    timer = Interleave()
    with tempfile.TemporaryDirectory(prefix="undemon-bench-") as tmp:
        trainer = Trainer(
            accelerator=accelerator,
            devices=1,
            precision=precision,
            max_steps=total_steps,
            logger=TensorBoardLogger(tmp, name="tb", version=""),
            log_every_n_steps=int(cfg.trainer.log_every_n_steps),
            callbacks=[timer],
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            limit_val_batches=0,
            num_sanity_val_steps=0,
            deterministic=False,
            default_root_dir=tmp,
        )
        started = time.perf_counter()
        trainer.fit(model, datamodule=CachedBatchModule(data_cfg))
        fit_seconds = time.perf_counter() - started
    rss_full = bc.peak_rss_mb()
    gpu_full = torch.cuda.max_memory_allocated() / 2**20 if on_gpu else None

    # The first `warmup` full intervals include allocator growth and one-off setup.
    full = bc.Timing(timer.full[warmup - 1 :] if warmup else timer.full)
    result: dict[str, Any] = {
        "model": model_name,
        "size": [height, width],
        "batch": batch_size,
        "loader": loader,
        "channels_last": channels_last,
        "precision": precision,
        "threads": torch.get_num_threads(),
        "steps_timed": len(full.samples),
        "global_step": int(trainer.global_step),
        "fit_seconds": fit_seconds,
        "first_step_seconds": timer.first_step,
        "full": full.summary(),
        "steps_per_s": 1.0 / full.median,
        "samples_per_s": batch_size / full.median,
        "peak_rss_mb_data": round(rss_data, 1),
        "peak_rss_mb_bare": round(rss_bare, 1),
        "peak_rss_mb_full": round(rss_full, 1),
        "accelerator": accelerator,
        "compile": compile_nets,
        "compile_losses": compile_losses,
        "fused_adam": model_cfg.optim.fused,
        "pooled_ssim_patch": pooled_ssim_patch,
        "device": torch.cuda.get_device_name(0) if on_gpu else bc.cpu_model(),
        "gpu_peak_mb_bare": gpu_bare,
        "gpu_peak_mb_full": gpu_full,
    }
    if loader == "cached":
        bare = bc.Timing(timer.bare[warmup:] or timer.bare)
        adam = bc.Timing(timer.adam[warmup:] or timer.adam)
        result.update(
            bare=bare.summary(),
            adam=adam.summary(),
            overhead=full.median / bare.median,
            overhead_vs_bare_plus_adam=full.median / (bare.median + adam.median),
            # Pairwise ratio: each full step against the bare step right after it.
            overhead_pairwise_median=bc.Timing(
                [f / b for f, b in zip(timer.full[warmup:], timer.bare[warmup + 1 :], strict=False)] or [0.0]
            ).median,
        )
    return result


# ------------------------------------------------------------------------------------- prototypes
def avg_pool3x3(t: Any) -> Any:
    """3x3 window means by ``F.avg_pool2d`` (monodepth's formulation, the project's before
    ``box_mean3x3``)."""
    import torch.nn.functional as F

    return F.avg_pool2d(t, kernel_size=3, stride=1)


def pooled_ssim(x: Any, y: Any, padding: str = "valid") -> Any:
    """:func:`undemon.losses.ssim` with its window means taken by :func:`avg_pool3x3`."""
    from undemon.losses import ssim

    return ssim(x, y, padding, window_mean=avg_pool3x3)


def gather_warp_horizontal(img: Any, disp: Any) -> Any:
    """``warp_horizontal(img, disp, "zeros")`` as an explicit 2-tap linear interpolation along rows.

    Column ``x + d·W`` is split into ``floor`` and fraction; the two neighbours are read with
    ``torch.gather`` from a zero-padded copy (so samples within 1 px outside ramp to 0, beyond read 0,
    as ``grid_sample``'s zeros padding with ``align_corners=True``). No permute/reshape to height-1
    images and no 2-D grid, and the backward is two scatter-adds instead of ``grid_sampler_2d_backward``.
    """
    import torch
    import torch.nn.functional as F

    b, c, h, w = img.shape
    x = torch.arange(w, device=img.device, dtype=img.dtype) + disp * w  # B,1,H,W
    x0 = torch.floor(x)
    frac = x - x0
    # Padded column index: image column k sits at k + 1; clamp to the pad columns 0 and w + 1, which hold
    # zeros, so any sample beyond the ramp reads 0.
    i0 = (x0 + 1).clamp(0, w + 1).long()
    i1 = (x0 + 2).clamp(0, w + 1).long()
    padded = F.pad(img, (1, 1))
    v0 = torch.gather(padded, 3, i0.expand(b, c, h, w))
    v1 = torch.gather(padded, 3, i1.expand(b, c, h, w))
    return v0 * (1 - frac) + v1 * frac


def compare_alternative(
    reference: Any, alternative: Any, inputs: tuple[Any, ...], repeats: int
) -> dict[str, Any]:
    """Forward + backward (of the output's mean) of ``reference(*inputs)`` and ``alternative(*inputs)``:
    timings, speed-up of the alternative, and the largest deviation of outputs and input gradients."""
    import torch

    leaves = tuple(t for t in inputs if t.requires_grad)

    def outputs_and_grads(fn: Any) -> tuple[Any, tuple[Any, ...]]:
        out = fn(*inputs)
        return out.detach(), torch.autograd.grad(out.mean(), leaves)

    def fwd_bwd(fn: Any) -> Any:
        return lambda: outputs_and_grads(fn)

    out_ref, g_ref = outputs_and_grads(reference)
    out_alt, g_alt = outputs_and_grads(alternative)
    # Two warm-up calls: a compiled function builds its graph in the first and may recompile once
    # when the shapes of the second call mark a dimension dynamic.
    t_ref = bc.time_calls(fwd_bwd(reference), repeats=repeats, warmup=2)
    t_alt = bc.time_calls(fwd_bwd(alternative), repeats=repeats, warmup=2)
    return {
        "reference": t_ref.summary(),
        "alternative": t_alt.summary(),
        "speedup": t_ref.median / t_alt.median,
        "max_abs_diff": float((out_ref - out_alt).abs().max()),
        "max_abs_grad_diff": max(float((a - b).abs().max()) for a, b in zip(g_ref, g_alt, strict=True)),
    }


def prototype_case(
    height: int, width: int, batch: int, repeats: int, threads: int | None = None, compiled: bool = True
) -> dict[str, Any]:
    """The loss functions against alternative implementations: forward+backward time and deviation.

    Shapes are those of one scale-0 stereo term of ``compute_losses`` (``2B,3,H,W`` images and a
    ``2B,1,H,W`` disparity) at ``height x width``. Each entry is ``"function → alternative"``; a
    speed-up above 1 means the alternative is faster. ``compiled`` adds the ``torch.compile``
    comparisons behind ``model.speed.compile_losses`` (minutes of compilation with a cold cache).
    """
    import torch

    from undemon.geometry import warp_horizontal
    from undemon.losses import appearance_loss, ssim

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    n = 2 * batch
    x = torch.rand(n, 3, height, width)
    y = (x + 0.1 * torch.randn_like(x)).clamp(0, 1).requires_grad_()
    src = x.clone().requires_grad_()
    # Disparities up to 30 % of the width, so many samples leave the image (tests the padding).
    disp = (0.3 * torch.rand(n, 1, height, width)).requires_grad_()

    def warp(img: Any, d: Any) -> Any:
        return warp_horizontal(img, -d)

    def gather_warp(img: Any, d: Any) -> Any:
        return gather_warp_horizontal(img, -d)

    cases: dict[str, tuple[Any, Any, tuple[Any, ...]]] = {
        "ssim → avg_pool2d": (ssim, pooled_ssim, (x, y)),
        "warp_horizontal → gather": (warp, gather_warp, (src, disp)),
    }
    if compiled:

        def compile_(fn: Any) -> Any:
            return torch.compile(fn, dynamic=True)

        cases.update(
            {
                "ssim (compiled) → avg_pool2d (compiled)": (compile_(ssim), compile_(pooled_ssim), (x, y)),
                "appearance_loss → compiled": (appearance_loss, compile_(appearance_loss), (x, y)),
                "warp_horizontal → compiled": (warp, compile_(warp), (src, disp)),
            }
        )
    out: dict[str, Any] = {"size": [height, width], "batch": n, "alternatives": {}}
    for name, (reference, alternative, inputs) in cases.items():
        out["alternatives"][name] = compare_alternative(reference, alternative, inputs, repeats)
    return out


# -------------------------------------------------------------------------------------------- run
#: Switches measured on the full model at the default size: case suffix -> train_case keyword arguments.
VARIANTS: dict[str, dict[str, Any]] = {
    "bf16-mixed": {"precision": "bf16-mixed"},
    "channels_last": {"channels_last": True},
    "compile_losses": {"compile_losses": True},
    "compile_all": {"compile_losses": True, "compile_nets": True},
    "unfused_adam": {"fused_adam": False},
    "avg_pool_ssim": {"pooled_ssim_patch": True},
    "real_loader": {"loader": "real"},
}


def run(
    quick: bool = False,
    repeats: int | None = None,
    models: list[str] | None = None,
    paper_size: bool = True,
    variants: list[str] | None = None,
    runs: int = 1,
) -> dict[str, Any]:
    """All cases of this topic (``variants``: a subset of :data:`VARIANTS`); returns the ``train``
    results section.

    ``runs > 1`` measures every ``d_dis_p`` case at the recipe's size (the candidates for the headline
    ratio) that many times, each in its own process (the 256x512 cases, minutes each, run once): this
    VM's speed drifts between minutes, and one process's ratio moved between 1.16 and 1.32 for the same
    code, so the figure is the median run (see `repeated_case`).
    """
    import torch

    threads = torch.get_num_threads()
    preset = "tiny" if quick else "default"
    steps = repeats or (2 if quick else 8)
    warmup = 1 if quick else 2
    batch = 2 if quick else 8
    h, w = DEFAULT_SIZE
    # d_dis_p first: the headline case is measured even if a later case fails or time runs out.
    chosen = models or (["d_dis_p"] if quick else ["d_dis_p", "d", "d_dis"])
    cases: dict[str, Any] = {}
    common = {"steps": steps, "warmup": warmup, "preset": preset, "threads": threads, "inline": quick}
    size = {"height": h, "width": w, "batch_size": batch}
    chosen_variants = [] if quick else (variants if variants is not None else list(VARIANTS))
    for name in chosen:
        cases[f"{name}@{h}x{w}b{batch}"] = repeated_case(
            runs if name == "d_dis_p" else 1, model_name=name, **size, **common
        )
    for variant in chosen_variants:
        cases[f"d_dis_p@{h}x{w}b{batch}+{variant}"] = repeated_case(
            runs, model_name="d_dis_p", **size, **VARIANTS[variant], **common
        )
    if paper_size and not quick:
        ph, pw = PAPER_SIZE
        paper = {"height": ph, "width": pw, "batch_size": 4, "steps": max(3, steps // 3), "warmup": 2}
        paper_common = {**paper, "model_name": "d_dis_p", "preset": preset, "threads": threads}
        cases[f"d_dis_p@{ph}x{pw}b4"] = repeated_case(1, **paper_common)
        # The compiled losses, the best configuration at the recipe's size, at the paper's size too.
        if "compile_losses" in chosen_variants:
            cases[f"d_dis_p@{ph}x{pw}b4+compile_losses"] = repeated_case(
                1, **paper_common, **VARIANTS["compile_losses"]
            )
    prototypes = {
        f"{h}x{w}b{batch}": bc.run_isolated(
            "bench_train:prototype_case",
            inline=quick,
            height=h,
            width=w,
            batch=batch,
            repeats=3 if quick else 20,
            threads=threads,
            compiled=not quick,
        )
    }
    if not quick:
        prototypes["256x512b4"] = bc.run_isolated(
            "bench_train:prototype_case",
            height=256,
            width=512,
            batch=4,
            repeats=10,
            threads=threads,
            compiled=False,  # the compiled comparisons are made at the recipe's size
        )
    default_key = f"d_dis_p@{h}x{w}b{batch}"
    # The headline is the best d_dis_p configuration at this size (each against its own bare nets, in the
    # same precision and layout), as the issue asks for the step "close to what the hardware allows";
    # the default eager fp32 figure is kept beside it.
    best_key = best_case(cases, default_key)
    paper_key = best_case(cases, f"d_dis_p@{PAPER_SIZE[0]}x{PAPER_SIZE[1]}b4")
    return {
        "cases": cases,
        "prototypes": prototypes,
        "runs": runs,
        "headline_case": best_key,
        "step_overhead_d_dis_p": cases.get(best_key, {}).get("overhead"),
        "step_overhead_d_dis_p_default": cases.get(default_key, {}).get("overhead"),
        "paper_size_case": paper_key,
        "step_overhead_d_dis_p_256x512": cases.get(paper_key, {}).get("overhead"),
    }


def best_case(cases: dict[str, Any], prefix: str) -> str:
    """The key of the lowest-overhead case among those named ``prefix`` or ``prefix+variant``
    (``prefix`` itself when none was measured)."""
    measured = {
        k: c for k, c in cases.items() if (k == prefix or k.startswith(prefix + "+")) and c.get("overhead")
    }
    return min(measured, key=lambda k: measured[k]["overhead"]) if measured else prefix


def repeated_case(runs: int, **kwargs: Any) -> dict[str, Any]:
    """`train_case` ``runs`` times, each in a fresh process; the result of the median run.

    The returned case is the run whose overhead is the median one (for an even count, the lower of the
    two middle runs), with ``runs``: each run's ``overhead``, ``overhead_pairwise_median``, full and bare
    medians (ms) and ``fit_seconds``, in the order measured. Failed runs are listed with their error and
    left out of the median; if all fail, the first error is returned.
    """
    results = [bc.run_isolated("bench_train:train_case", **kwargs) for _ in range(max(1, runs))]
    if runs <= 1:
        return results[0]
    good = [r for r in results if r.get("overhead") is not None]
    if not good:
        return results[0]
    ranked = sorted(good, key=lambda r: r["overhead"])
    case = dict(ranked[(len(ranked) - 1) // 2])
    case["runs"] = [
        {"error": r["error"].splitlines()[0]}
        if "error" in r
        else {
            "overhead": r.get("overhead"),
            "overhead_pairwise_median": r.get("overhead_pairwise_median"),
            "full_ms": r["full"]["median_s"] * 1e3,
            "bare_ms": r.get("bare", {}).get("median_s", float("nan")) * 1e3,
            "fit_seconds": r.get("fit_seconds"),
        }
        for r in results
    ]
    return case


def print_tables(result: dict[str, Any]) -> None:
    rows = []
    for key, case in result["cases"].items():
        if "error" in case:
            rows.append([key, "error"] + ["-"] * 7)
            continue
        rows.append(
            [
                key,
                case["full"]["median_s"] * 1e3,
                case.get("bare", {}).get("median_s", float("nan")) * 1e3,
                case.get("adam", {}).get("median_s", float("nan")) * 1e3,
                case.get("overhead"),
                case.get("overhead_vs_bare_plus_adam"),
                case["samples_per_s"],
                case["steps_timed"],
                case["peak_rss_mb_full"],
            ]
        )
    bc.print_table(
        "Training step: full (Trainer: augmentation + losses + backward + Adam + logging) vs bare nets",
        [
            "case",
            "full ms",
            "bare f+b ms",
            "adam ms",
            "full/bare",
            "full/(bare+adam)",
            "samples/s",
            "n",
            "peak RSS MB",
        ],
        rows,
    )
    for key, case in result["cases"].items():
        if "error" in case:
            print(f"{key}: {case['error'].splitlines()[0]}")
    rows = []
    for key, proto in result["prototypes"].items():
        if "error" in proto:
            rows.append([key, "error", "-", "-", "-", "-"])
            continue
        for name, p in proto["alternatives"].items():
            rows.append(
                [
                    f"{name} {key}",
                    p["reference"]["median_s"] * 1e3,
                    p["alternative"]["median_s"] * 1e3,
                    p["speedup"],
                    p["max_abs_diff"],
                    p["max_abs_grad_diff"],
                ]
            )
    bc.print_table(
        "Loss functions vs alternatives (forward + backward of one scale-0 stereo term)",
        ["function → alternative", "function ms", "alternative ms", "speed-up", "max|Δ| out", "max|Δ| grad"],
        rows,
    )


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument("--models", default=None, help="comma-separated subset of d,d_dis,d_dis_p")
    parser.add_argument("--no-paper-size", action="store_true", help="skip the 256x512 case")
    args = parser.parse_args()
    models = args.models.split(",") if args.models else None
    result = run(quick=args.quick, repeats=args.repeats, models=models, paper_size=not args.no_paper_size)
    result["command"] = bc.command_line()
    print_tables(result)
    if args.json:
        bc.write_json_atomic(args.json, result)


if __name__ == "__main__":
    main()
