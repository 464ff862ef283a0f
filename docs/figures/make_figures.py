"""Draw the README's figures from one finished training run.

    python docs/figures/make_figures.py RUN_DIR OUT_DIR [--world DIR] [--frames 0,20] [--scale 2]

RUN_DIR is a ``train.py`` run directory (its ``checkpoints/last.ckpt``, its ``tensorboard/`` events and,
to find the data, its ``.hydra/config.yaml``). Writes into OUT_DIR:

- ``reconstructions.png``: one row per test frame: the left input image, the predicted left disparity
  (colour-mapped), the BIS reconstruction of the left view (the right image warped by that disparity) and
  the DISNet reconstruction of the left view (what the deep sampler makes of the same inputs).
- ``recon_loss.png``: ``train/recon_bis``, ``train/recon_dis`` (and the ``val/`` points where the run
  logged them) against the optimizer step, read from the event files. (The paper's Figure 5 compares
  runs with and without DISNet: ``ablation_figures.py``.)

Uses only the model's public API (``UnDEMoN.load_from_checkpoint``, ``reconstruct``) and ``undemon.viz``;
images are read with PIL and resized as the data loader does (BOX filter to the network size). Drawn with
PIL, no plotting dependency.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from undemon.model import UnDEMoN
from undemon.viz import colorize, make_grid, save_png

COLUMN_TITLES = ("input (left image)", "predicted disparity", "BIS reconstruction", "DISNet reconstruction")
CURVE_COLOURS = {
    "recon_bis": (31, 119, 180),
    "recon_dis": (214, 39, 40),
}
CURVE_LABELS = {
    "recon_bis": "BIS",
    "recon_dis": "DISNet",
}


# ------------------------------------------------------------------------------------ inputs
def world_root(run_dir: Path) -> Path:
    """The data root the run trained on, from its ``.hydra/config.yaml`` (``data.root``)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    root = OmegaConf.select(cfg, "data.root")
    if root is None:
        raise SystemExit(f"{run_dir}/.hydra/config.yaml has no data.root: pass --world DIR")
    return Path(str(root))


def test_frames(world: Path, indices: list[int]) -> list[tuple[str, Path, Path]]:
    """``(name, left png, right png)`` of the chosen lines of the world's raw test split."""
    lines = (world / "raw" / "splits" / "test_files.txt").read_text().split("\n")
    lines = [line for line in lines if line.strip()]
    out = []
    for i in indices:
        folder, frame, side = lines[i].split()
        if side != "l":
            raise SystemExit(f"test line {i} names camera {side!r}; pick a line of the left camera")
        name = f"{int(frame):010d}.png"
        drive = world / "raw" / folder
        out.append(
            (f"{folder} {frame}", drive / "image_02" / "data" / name, drive / "image_03" / "data" / name)
        )
    return out


def read_image(path: Path, height: int, width: int) -> torch.Tensor:
    """``3,H,W`` float in [0, 1] at the network size (PIL BOX, as the data loader resizes)."""
    with Image.open(path) as img:
        rgb = img.convert("RGB").resize((width, height), Image.Resampling.BOX)
    return torch.from_numpy(np.asarray(rgb, dtype=np.float32) / 255.0).permute(2, 0, 1).contiguous()


# ------------------------------------------------------------------------------ reconstructions
def reconstructions_png(ckpt: Path, world: Path, indices: list[int], out: Path, scale: int) -> list[str]:
    model = UnDEMoN.load_from_checkpoint(str(ckpt), map_location="cpu")
    model.eval()
    h, w = int(model.hparams["height"]), int(model.hparams["width"])
    frames = test_frames(world, indices)
    left = torch.stack([read_image(p, h, w) for _, p, _ in frames])
    right = torch.stack([read_image(p, h, w) for _, _, p in frames])
    with torch.no_grad():
        views = model.reconstruct({"left": left, "right": right})
    if "dis_left" not in views:
        raise SystemExit(f"{ckpt} has no DISNet (model without disnet): train model=d_dis or d_dis_p")
    disp = colorize(views["disp_left"].float(), cmap="magma")
    rows = [
        torch.stack([views["target_left"][i], disp[i], views["bis_left"][i], views["dis_left"][i]]).float()
        for i in range(len(frames))
    ]
    grid = make_grid(rows, padding=2).clamp(0.0, 1.0)
    if scale > 1:  # nearest: every pixel of the network output stays visible as it is
        grid = grid.repeat_interleave(scale, dim=1).repeat_interleave(scale, dim=2)
    tile_w = (grid.shape[2] - 2 * scale) / len(COLUMN_TITLES)
    header = Image.new("RGB", (grid.shape[2], 18), "white")
    draw = ImageDraw.Draw(header)
    for c, title in enumerate(COLUMN_TITLES):
        draw.text((2 * scale + c * tile_w + 4, 4), title, fill="black")
    body = Image.fromarray((grid.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8))
    canvas = Image.new("RGB", (body.width, header.height + body.height), "white")
    canvas.paste(header, (0, 0))
    canvas.paste(body, (0, header.height))
    save_png(out, torch.from_numpy(np.asarray(canvas).copy()).permute(2, 0, 1))
    return [name for name, _, _ in frames]


# ------------------------------------------------------------------------------------- curves
def read_curves(event_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every ``train/recon_*`` and ``val/recon_*`` scalar of the run: tag → [(step, value)], by step.

    A resumed run leaves several event files; a step logged twice keeps its last value.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    curves: dict[str, dict[int, float]] = {}
    for path in sorted(event_dir.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            if tag.split("/")[0] in ("train", "val") and tag.split("/")[-1] in CURVE_COLOURS:
                for event in acc.Scalars(tag):
                    curves.setdefault(tag, {})[int(event.step)] = float(event.value)
    if not curves:
        raise SystemExit(f"no train/recon_* or val/recon_* scalars in {event_dir}")
    return {tag: sorted(points.items()) for tag, points in curves.items()}


def _nice_step(span: float, ticks: int = 5) -> float:
    raw = max(span, 1e-12) / ticks
    power = 10 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


#: One drawn series: legend label, RGB colour, (step, value) points, "line" or "dot".
Series = tuple[str, tuple[int, int, int], list[tuple[int, float]], str]


def plot_png(series: list[Series], out: Path, title: str, size: tuple[int, int] = (760, 420)) -> None:
    """Draw ``series`` against the optimizer step (a line through the points, or a ring at each) into a
    PNG with ticks, a light grid and the legend on the right (series with an empty label stay out of it)."""
    width, height = size
    left, right, top, bottom = 70, 190, 34, 46
    x0, y0, x1, y1 = left, top, width - right, height - bottom
    steps = [s for _, _, points, _ in series for s, _ in points]
    values = [v for _, _, points, _ in series for _, v in points]
    s_lo = 0
    s_hi = math.ceil(max(steps) / _nice_step(max(steps))) * _nice_step(max(steps))  # end on a tick
    v_lo, v_hi = min(values), max(values)
    pad = 0.05 * (v_hi - v_lo or 1.0)
    v_lo, v_hi = v_lo - pad, v_hi + pad

    def px(step: float, value: float) -> tuple[float, float]:
        return (
            x0 + (step - s_lo) / (s_hi - s_lo or 1) * (x1 - x0),
            y1 - (value - v_lo) / (v_hi - v_lo) * (y1 - y0),
        )

    image = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(image)
    draw.rectangle((x0, y0, x1, y1), outline="black")
    tick = _nice_step(s_hi - s_lo)
    s = 0.0
    while s <= s_hi + 1e-9:
        x, _ = px(s, v_lo)
        draw.line((x, y1, x, y1 + 5), fill="black")
        label = f"{s:g}"
        draw.text((x - 3 * len(label), y1 + 8), label, fill="black")
        s += tick
    tick = _nice_step(v_hi - v_lo)
    v = math.ceil(v_lo / tick) * tick
    while v <= v_hi + 1e-12:
        _, y = px(s_lo, v)
        draw.line((x0 - 5, y, x0, y), fill="black")
        draw.line((x0 + 1, y, x1 - 1, y), fill=(230, 230, 230))
        label = f"{v:.3g}"
        draw.text((x0 - 10 - 6 * len(label), y - 5), label, fill="black")
        v += tick
    draw.text(((x0 + x1) / 2 - 40, y1 + 26), "optimizer step", fill="black")
    draw.text((x0, 12), title, fill="black")

    row = 0
    for label, colour, points, kind in series:
        if kind == "line":
            if len(points) > 1:
                draw.line([px(s, v) for s, v in points], fill=colour, width=2)
        for s, v in points if kind == "dot" else ():
            x, y = px(s, v)
            draw.ellipse((x - 4, y - 4, x + 4, y + 4), outline=colour, width=2)
        if not label:  # drawn, not in the legend
            continue
        ly, lx = y0 + 6 + 16 * row, x1 + 12
        row += 1
        if kind == "line":
            draw.line((lx, ly + 6, lx + 22, ly + 6), fill=colour, width=2)
        else:
            draw.ellipse((lx + 7, ly + 2, lx + 15, ly + 10), outline=colour, width=2)
        draw.text((lx + 28, ly), label, fill="black")
    save_png(out, torch.from_numpy(np.asarray(image).copy()).permute(2, 0, 1))


def curves_png(curves: dict[str, list[tuple[int, float]]], out: Path) -> None:
    """The reconstruction-loss figure: each ``train/`` curve as a line, its ``val/`` points as rings."""
    series: list[Series] = []
    for name, colour in CURVE_COLOURS.items():
        for stage, kind in (("train", "line"), ("val", "dot")):
            if curves.get(f"{stage}/{name}"):
                series.append((f"{stage} {CURVE_LABELS[name]}", colour, curves[f"{stage}/{name}"], kind))
    plot_png(series, out, "reconstruction loss: finest-scale appearance loss, both views")


# --------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--world", type=Path, help="synthetic world root (default: the run's data.root)")
    parser.add_argument("--ckpt", type=Path, help="checkpoint (default: RUN_DIR/checkpoints/last.ckpt)")
    parser.add_argument("--frames", default="0,20", help="lines of the test split, comma-separated")
    parser.add_argument("--scale", type=int, default=2, help="nearest-neighbour enlargement of the grid")
    args = parser.parse_args(argv)

    torch.manual_seed(0)
    ckpt = args.ckpt or args.run_dir / "checkpoints" / "last.ckpt"
    world = args.world or world_root(args.run_dir)
    indices = [int(i) for i in args.frames.split(",")]
    args.out_dir.mkdir(parents=True, exist_ok=True)
    names = reconstructions_png(ckpt, world, indices, args.out_dir / "reconstructions.png", args.scale)
    print(f"{args.out_dir / 'reconstructions.png'}: {ckpt}, test frames {', '.join(names)}")
    curves = read_curves(args.run_dir / "tensorboard")
    curves_png(curves, args.out_dir / "recon_loss.png")
    summary = ", ".join(
        f"{tag} ({len(p)} points, last {p[-1][1]:.4f} at step {p[-1][0]})" for tag, p in curves.items()
    )
    print(f"{args.out_dir / 'recon_loss.png'}: {summary}")


if __name__ == "__main__":
    main()
