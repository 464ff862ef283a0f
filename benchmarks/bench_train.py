"""Training-step cost of ``d``, ``d_dis``, ``d_dis_p`` against the bare networks, and where the rest goes.

What is measured (``train`` section of ``benchmarks/results.json``):

* **full step**: the real Lightning loop — ``Trainer.fit`` of :class:`undemon.model.UnDEMoN` with the
  real :class:`~undemon.data.datamodule.StereoDataModule` hooks, so every step includes the batch
  transfer, the on-device augmentation (``on_after_batch_transfer``), ``training_step`` (all losses and
  warps, the non-finite check, ``self.log_dict``), backward, Adam, the lr scheduler and the loop's own
  bookkeeping. The Trainer has the recipe's TensorBoard logger (in a temp dir, ``log_every_n_steps``
  of the recipe) but no checkpointing, progress bar, model summary or validation. The batch is a real
  un-augmented training batch of the synthetic world, decoded once and fed from memory, so the figure
  is the step alone; the loader is measured by ``bench_loader.py`` (and ``+real_loader`` here runs the
  same loop with the real DataLoader to show the end-to-end effect).
* **bare**: the same nets' forward + backward with a trivial loss (sum of the output means), on inputs
  of the same shapes (DispNet ``B,3,H,W``, DISNet ``2B,4,H,W`` with DispNet's disparity as its 4th
  channel, as in the model, PoseNet ``B,3n,H,W``), timed inside the same process right after every
  full step (a callback), so each full/bare pair sees the same machine load. ``adam``: one Adam step
  over parameters of the same shapes, timed the same way.
* ``overhead = median(full) / median(bare)``; ``overhead_vs_bare_plus_adam`` also counts the optimizer
  step as unavoidable work. The headline ``step_overhead_d_dis_p_eager`` (``_256x512``) is the default
  eager float32 ``d_dis_p`` step at the recipe's 64x128 batch 8 (the paper's 256x512 batch 4): the
  median of ``runs`` measurements, each in its own process.
* ``losses``: forward + backward of each loss function and warp of the step at its scale-0 shapes, and
  how often the step calls it — where the time between bare and full goes.

    python benchmarks/bench_train.py [--quick] [--models d,d_dis,d_dis_p] [--runs 3] [--json out.json]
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


def first_batch(data_cfg: Any) -> dict[str, Any]:
    """The first ``batch_size`` training samples, collated, not augmented (CPU).

    Samples repeat cyclically when the split is shorter than the batch (the ``tiny`` world used by the
    smoke and GPU runs has 4 training samples); the datamodule is built with batch 1 for that reason.
    """
    import dataclasses

    from undemon.data.datamodule import StereoDataModule
    from undemon.data.datasets import collate

    dm = StereoDataModule(dataclasses.replace(data_cfg, batch_size=1))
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
    DISNet's stereo pair (its disparities come from DispNet in `bare_step`) and PoseNet's snippet."""
    import torch

    left, right = batch["left"], batch["right"]
    inputs: dict[str, Any] = {"dispnet": left}
    if model.has_disnet:
        inputs["disnet"] = (left, right)
    if model.has_posenet:
        inputs["posenet"] = torch.cat((left, batch["sources"].flatten(1, 2)), dim=1)
    return inputs


def bare_step(model: Any, inputs: dict[str, Any], autocast_dtype: Any = None) -> None:
    """Forward + backward of every net with a trivial loss (the sum of the output means), then drop the
    gradients.

    The nets are wired as in the model: DISNet rebuilds both views from DispNet's finest ``d_l``, ``d_r``
    (`~undemon.nets.disnet.stereo_sample`), so the backward runs through DISNet's input into DispNet as
    the full step's does; that is network work, not loss overhead. ``autocast_dtype`` (e.g.
    ``torch.bfloat16``) runs the forward under autocast, as the Trainer's ``bf16-mixed`` precision does
    for the full step, so the two stay comparable.
    """
    import contextlib

    import torch

    from undemon.nets import stereo_sample

    device_type = next(model.parameters()).device.type
    autocast = (
        torch.autocast(device_type, dtype=autocast_dtype)
        if autocast_dtype is not None
        else contextlib.nullcontext()
    )
    with torch.enable_grad(), autocast:
        outputs = list(model.dispnet(inputs["dispnet"]))
        if model.has_disnet:
            left, right = inputs["disnet"]
            d0 = outputs[0].to(left.dtype)
            outputs += stereo_sample(model.disnet, left, right, d0[:, 0:1], d0[:, 1:2])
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
    benchmark: bool | None = None,
    extra: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Full steps (Trainer) interleaved with bare forward+backward steps; one spawned child runs this.

    ``loader="cached"`` feeds one decoded batch from memory; ``"real"`` uses the datamodule's real
    DataLoader (workers decode PNGs while the step runs), bare steps are then skipped.
    ``channels_last``, ``compile_nets``, ``compile_losses`` (``model.speed.*``), ``fused_adam``
    (``model.optim.fused``) and ``precision`` (a Lightning precision string) are set through the model
    config as a user would; ``accelerator="gpu"`` runs on the first CUDA device (``bench_gpu.py``),
    where ``benchmark`` is the Trainer's (``torch.backends.cudnn.benchmark``). ``extra``: more config
    overrides (e.g. ``data.num_frames=1``).
    """
    import torch
    from lightning.pytorch import Callback, Trainer, seed_everything
    from lightning.pytorch.loggers import TensorBoardLogger

    from undemon.data.datamodule import StereoDataModule
    from undemon.model import UnDEMoN

    if threads:
        torch.set_num_threads(threads)
    warnings.filterwarnings("ignore")  # Lightning's "few workers" / "no val" advice is not the point here
    seed_everything(0, workers=True)
    data_cfg, model_cfg, cfg = bc.data_config(preset, height, width, batch_size, model_name, extra)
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

    class CachedBatchModule(StereoDataModule):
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
            benchmark=benchmark,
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


# ----------------------------------------------------------------------------------------- losses
def loss_case(
    height: int, width: int, batch: int, repeats: int, threads: int | None = None, model_name: str = "d_dis_p"
) -> dict[str, Any]:
    """Forward + backward of each loss term the recipe's ``model_name`` lists (``model.loss.terms``), on
    the nets' outputs of one step (a spawned child runs this): where the step's time beyond the bare
    nets goes.

    The nets' outputs (disparities, DISNet's images, PoseNet's poses) are computed once and fed to every
    repeat as leaf tensors, so a term's figure is its own work: its warps, maps, reductions and their
    backward (the target pyramid of :class:`~undemon.terms.LossInputs` included). Each term runs once
    per step, so its time is its time per step.
    """
    import torch

    from undemon.model import UnDEMoN
    from undemon.terms import LossInputs

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    _, model_cfg, _ = bc.data_config("default", height, width, batch, model_name)
    model = UnDEMoN(model=model_cfg, height=height, width=width, num_frames=3)
    g = torch.Generator().manual_seed(0)
    left = torch.rand(batch, 3, height, width, generator=g)
    k = torch.tensor([[0.58 * width, 0.0, width / 2], [0.0, 1.92 * height, height / 2], [0.0, 0.0, 1.0]])
    step = {
        "left": left,
        "right": torch.roll(left, -2, dims=-1),
        "sources": (left[:, None] + 0.05 * torch.rand(batch, 2, 3, height, width, generator=g)).clamp(0, 1),
        "K": k.expand(batch, 3, 3).clone(),
        "baseline": torch.full((batch,), 0.54),
    }
    with torch.no_grad():
        outputs = {name: _net_output(name, net, step, model) for name, net in model.nets().items()}

    def leaf(value: Any) -> Any:
        return tuple(leaf(v) for v in value) if isinstance(value, tuple) else value.clone().requires_grad_()

    def one_term(term: Any, weight: float) -> None:
        nets = {name: _Fixed(leaf(out)) for name, out in outputs.items()}
        (weight * term(LossInputs(nets, step, model.cfg.loss.num_scales, model.photometric))).backward()

    out: dict[str, Any] = {"size": [height, width], "batch": batch, "model": model_name, "terms": {}}
    for name, (weight, term) in model.loss_terms.items():
        timing = bc.time_calls(lambda t=term, w=weight: one_term(t, w), repeats=repeats, warmup=1)
        out["terms"][name] = timing.summary()
    return out


class _Fixed:
    """A net whose outputs are fixed: calling it, or DISNet's ``sample``, returns them."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def __call__(self, _input: Any) -> Any:
        return self.value

    def sample(self, *_args: Any) -> list[Any]:
        return list(self.value)


def _net_output(name: str, net: Any, step: dict[str, Any], model: Any) -> Any:
    """A net's output in a training step of ``model`` (DISNet's disparities a constant)."""
    import torch

    from undemon.nets import stereo_sample

    left, right = step["left"], step["right"]
    if name == "dispnet":
        return net(left)
    if name == "disnet":
        disp = torch.full_like(left[:, :1], model.cfg.init_disp or 0.03)
        return tuple(stereo_sample(net, left, right, disp, disp))
    return net(torch.cat((left, step["sources"].flatten(1, 2)), dim=1))


# -------------------------------------------------------------------------------------------- run
#: Switches measured on the full model at the recipe's size: case suffix -> train_case keyword arguments.
VARIANTS: dict[str, dict[str, Any]] = {
    "bf16-mixed": {"precision": "bf16-mixed"},
    "channels_last": {"channels_last": True},
    "compile_losses": {"compile_losses": True},
    "compile_all": {"compile_losses": True, "compile_nets": True},
    "unfused_adam": {"fused_adam": False},
    "real_loader": {"loader": "real"},
}
#: The variants of a default run (the others on request: ``--train-variants``): the recipe's precision
#: on CPUs with bf16 units.
DEFAULT_VARIANTS: tuple[str, ...] = ("bf16-mixed",)
HEADLINE = "d_dis_p@64x128b8"
HEADLINE_256 = "d_dis_p@256x512b4"
#: The stereo-folder recipe's step (conf/experiment/stereo_folder.yaml: ``d_dis``, 256x320, batch 1, one
#: frame, its ``init_disp``, the CPU's precision) on the benchmark world's images at that size; its case
#: is ``<model>@<h>x<w>b<batch>+stereo_folder``.
STEREO_FOLDER = {
    "model_name": "d_dis",
    "height": 256,
    "width": 320,
    "batch_size": 1,
    "extra": ("data.num_frames=1", "model.init_disp=0.05"),
}


def run(
    quick: bool = False,
    repeats: int | None = None,
    models: list[str] | None = None,
    paper_size: bool = True,
    variants: list[str] | None = None,
    runs: int = 3,
    stereo_folder: bool = True,
) -> dict[str, Any]:
    """All cases of this topic (``variants``: a subset of :data:`VARIANTS`); returns the ``train``
    results section.

    The two headline cases (eager float32 ``d_dis_p`` at 64x128 batch 8 and 256x512 batch 4) are each
    measured ``runs`` times in separate processes and reported as the median run: this VM's speed
    drifts between minutes, and one process's ratio moved by ±0.1 for the same code.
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
    chosen_variants = [] if quick else list(DEFAULT_VARIANTS if variants is None else variants)
    common = {"steps": steps, "warmup": warmup, "preset": preset, "threads": threads, "inline": quick}
    size = {"height": h, "width": w, "batch_size": batch}
    cases: dict[str, Any] = {}
    for name in chosen:
        cases[f"{name}@{h}x{w}b{batch}"] = repeated_case(
            runs if name == "d_dis_p" and not quick else 1, model_name=name, **size, **common
        )
    for variant in chosen_variants:
        cases[f"d_dis_p@{h}x{w}b{batch}+{variant}"] = repeated_case(
            1, model_name="d_dis_p", **size, **VARIANTS[variant], **common
        )
    if paper_size and not quick:
        ph, pw = PAPER_SIZE
        paper = {"height": ph, "width": pw, "batch_size": 4, "steps": max(3, steps // 3), "warmup": 1}
        cases[f"d_dis_p@{ph}x{pw}b4"] = repeated_case(
            runs, model_name="d_dis_p", preset=preset, threads=threads, **paper
        )
    stereo_case = ""
    if stereo_folder:
        from undemon.machine import cpu_precision

        recipe = {**STEREO_FOLDER, "precision": cpu_precision(), "steps": 6, "warmup": 2}
        if quick:  # the code path only, at the smoke size
            recipe.update(height=h, width=w, steps=steps, warmup=warmup, inline=True)
        size = f"{recipe['height']}x{recipe['width']}b{recipe['batch_size']}"
        stereo_case = f"{recipe['model_name']}@{size}+stereo_folder"
        cases[stereo_case] = repeated_case(1 if quick else runs, **recipe, preset=preset, threads=threads)
    losses = {
        f"{h}x{w}b{batch}": bc.run_isolated(
            "bench_train:loss_case",
            inline=quick,
            height=h,
            width=w,
            batch=batch,
            repeats=2 if quick else 10,
            threads=threads,
        )
    }
    headline = f"d_dis_p@{h}x{w}b{batch}"
    return {
        "cases": cases,
        "losses": losses,
        "runs": runs,
        "step_overhead_d_dis_p_eager": cases.get(headline, {}).get("overhead"),
        "step_overhead_d_dis_p_eager_256x512": cases.get(HEADLINE_256, {}).get("overhead"),
        "step_overhead_stereo_folder": cases.get(stereo_case, {}).get("overhead"),
        "step_overhead_stereo_folder_precision": cases.get(stereo_case, {}).get("precision"),
    }


def repeated_case(runs: int, **kwargs: Any) -> dict[str, Any]:
    """`train_case` ``runs`` times, each in a fresh process; the run with the median overhead
    (:func:`bench_common.median_run`), with every run's ``overhead`` in ``runs``."""
    results = [bc.run_isolated("bench_train:train_case", **kwargs) for _ in range(max(1, runs))]
    return results[0] if runs <= 1 else bc.median_run(results, "overhead")


def tables(result: dict[str, Any]) -> list[bc.Table]:
    rows = []
    for key, case in result["cases"].items():
        if "error" in case:
            print(f"{key}: {case['error'].splitlines()[0]}")
            rows.append([key, "error", *["-"] * 7])
            continue
        runs = [r.get("overhead") for r in case.get("runs", [])]
        spread = f" (runs: {', '.join(bc.format_significant(v) for v in runs)})" if runs else ""
        rows.append(
            [
                key,
                case["full"]["median_s"] * 1e3,
                case.get("bare", {}).get("median_s", float("nan")) * 1e3,
                case.get("adam", {}).get("median_s", float("nan")) * 1e3,
                bc.format_significant(case.get("overhead")) + spread,
                case.get("overhead_vs_bare_plus_adam"),
                case["samples_per_s"],
                case["steps_timed"],
                case["peak_rss_mb_full"],
            ]
        )
    out = [
        bc.Table(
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
    ]
    for key, part in result.get("losses", {}).items():
        if "error" in part:
            print(f"losses {key}: {part['error'].splitlines()[0]}")
            continue
        out.append(
            bc.Table(
                f"Loss terms of {part['model']}, {key}, every scale (forward + backward per step, median)",
                ["term", "ms per step", "n"],
                [[name, f["median_s"] * 1e3, f["n"]] for name, f in part["terms"].items()],
            )
        )
    return out


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument("--models", default=None, help="comma-separated subset of d,d_dis,d_dis_p")
    parser.add_argument("--variants", default=None, help=f"comma-separated subset of {','.join(VARIANTS)}")
    parser.add_argument("--runs", type=int, default=3, help="processes per headline case (median run)")
    parser.add_argument("--no-paper-size", action="store_true", help="skip the 256x512 case")
    parser.add_argument("--no-stereo-folder", action="store_true", help="skip the stereo-folder recipe case")
    args = parser.parse_args()
    usage = bc.Usage()
    result = run(
        quick=args.quick,
        repeats=args.repeats,
        models=args.models.split(",") if args.models else None,
        paper_size=not args.no_paper_size,
        stereo_folder=not args.no_stereo_folder,
        variants=[v for v in args.variants.split(",") if v] if args.variants is not None else None,
        runs=args.runs,
    )
    bc.finish(sys.modules[__name__], result, usage, args.json)


if __name__ == "__main__":
    main()
