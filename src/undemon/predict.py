"""Run a trained DispNet on your own images, folders of images or videos, and write disparity and depth.

``run(...)`` is the whole of ``python predict.py`` (the root script only composes the Hydra config), so
tests and notebooks call it in-process.

Inputs
------
* an image (``.png``, ``.jpg``, ``.jpeg``);
* a folder: every ``.png``/``.jpg``/``.jpeg`` directly inside it, sorted by name (other files are ignored);
* a multi-frame ``.gif``/``.tif``/``.tiff`` (read with Pillow, no extra dependency);
* a video (``.mp4``, ``.avi``, ``.mov``, ``.mkv``, ``.webm``), read with the optional PyAV package
  (``pip install 'av>=14'``; without it a video input fails at once with that hint).

Frames of a multi-frame input are named ``<stem>_<index:06d>``. An input that cannot be read is reported
by name and skipped; the others are still written, and :class:`PredictResult` lists the failures so the
caller can exit non-zero.

Outputs (per frame, at the input's own size)
--------------------------------------------
* ``<stem>_disp.png``: the left disparity, colour-mapped (magma; per-image range from the minimum to the
  95th percentile, as monodepth2 shows it, so near objects do not wash out the rest);
* ``<stem>_depth.png``: metric depth as 16-bit PNG in the KITTI convention (metres·256, clipped to
  ``[1, 65535]`` for valid pixels, 0 = invalid);
* with ``save_npy``: ``<stem>_disp.npy`` (float32 ``H,W``, fraction of the width) and ``<stem>_depth.npy``
  (float32 ``H,W``, metres);
* with ``save_ply``: ``<stem>.ply``, a coloured metric point cloud (binary little-endian PLY, float32
  ``x y z`` in metres in the camera frame: x right, y down, z forward; uchar ``red green blue`` from the
  input image) of every pixel with a depth in ``(0, ply_max_depth]``, back-projected with the
  intrinsics at the input size (:func:`intrinsics_fn`).

Metric depth
------------
``depth = focal · baseline / (disp · W_input)`` (docs/design.md). A stereo-trained network predicts the
disparity its *training* rig would see, so the baseline defaults to the checkpoint's training baseline.
The focal length, in pixels at the input size, is in order of precedence:

1. ``focal``: given by the user (the same value for every input, so use it for inputs of one camera);
2. ``calib``: ``P_rect_02[0,0]`` of a KITTI ``calib_cam_to_cam.txt``, rescaled by
   ``W_input / W_calib`` where the file's ``S_rect_02`` gives the calibrated width ``W_calib`` (without
   ``S_rect_02`` the calibration is taken to be at the input size);
3. default: the training intrinsics, ``fx`` normalised by width from the checkpoint, times ``W_input``,
   i.e. the assumption that the images come from a camera with the training camera's field of view.
"""

from __future__ import annotations

import importlib.util
import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image, ImageSequence, UnidentifiedImageError
from rich.progress import Progress

from undemon.checkpoint import build_dispnet
from undemon.data.base import resize_intrinsics_pixel_centres
from undemon.data.datamodule import intrinsics_from_camera_info
from undemon.errors import ConfigError, DataError
from undemon.geometry import backproject, disp_to_depth
from undemon.inference import (
    DisparityNet,
    predict_disparity,
    prepare_dispnet,
    resolve_device,
)
from undemon.io import atomic_open
from undemon.kitti.calib import load_cam_to_cam_calib
from undemon.kitti.files import image_to_tensor, read_image, write_uint16_png
from undemon.viz import colorize, save_png

log = logging.getLogger(__name__)

IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")
FRAME_STACK_SUFFIXES: tuple[str, ...] = (".gif", ".tif", ".tiff")
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".avi", ".mov", ".mkv", ".webm")
Device = Literal["auto", "cpu", "cuda"]


@dataclass(frozen=True)
class Frame:
    """One image to predict: the output stem and the decoded RGB image."""

    name: str
    image: Image.Image


@dataclass
class PredictResult:
    """What a run wrote (frame stems, in order) and what it could not read (input name -> reason)."""

    written: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        """``"3 ok, 1 failed: bad.png"`` (or ``"3 ok, 0 failed"``)."""
        line = f"{len(self.written)} ok, {len(self.failed)} failed"
        return f"{line}: {', '.join(self.failed)}" if self.failed else line


# --------------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------------


def list_inputs(path: str | Path) -> list[Path]:
    """The input files of ``path`` (an image, a multi-frame image, a video, or a folder of images).

    Raises:
        DataError: the path does not exist, a folder holds no images, the suffix is not supported, or
            the input is a video and PyAV is not installed.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise DataError(path, f"folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
        return files
    if not path.exists():
        raise DataError(path, "input not found (expected an image, a folder of images or a video)")
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES and importlib.util.find_spec("av") is None:
        raise DataError(path, "reading videos needs the optional PyAV package: pip install 'av>=14'")
    if suffix not in (*IMAGE_SUFFIXES, *FRAME_STACK_SUFFIXES, *VIDEO_SUFFIXES):
        supported = ", ".join((*IMAGE_SUFFIXES, *FRAME_STACK_SUFFIXES, *VIDEO_SUFFIXES))
        raise DataError(path, f"unsupported input type {suffix or '(no suffix)'!r}; supported: {supported}")
    return [path]


def output_stems(files: Sequence[Path]) -> list[str]:
    """Output stem of each input: its file stem, or ``<stem>_<ext>`` where stems collide (a.png, a.jpg)."""
    stems = [p.stem for p in files]
    return [p.stem if stems.count(p.stem) == 1 else f"{p.stem}_{p.suffix[1:].lower()}" for p in files]


def _stack_frames(path: Path, stem: str) -> Iterator[Frame]:
    """Frames of a GIF / TIFF; a single-frame file yields one frame named ``stem``."""
    try:
        with Image.open(path) as img:
            count = getattr(img, "n_frames", 1)
            for index, page in enumerate(ImageSequence.Iterator(img)):
                yield Frame(stem if count == 1 else f"{stem}_{index:06d}", page.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise DataError(path, f"corrupt or truncated image ({err})") from None


def _video_frames(path: Path, stem: str) -> Iterator[Frame]:
    """Frames of the first video stream, decoded with PyAV (checked to be installed by list_inputs)."""
    import av

    try:
        with av.open(str(path)) as container:
            for index, frame in enumerate(container.decode(video=0)):
                yield Frame(f"{stem}_{index:06d}", frame.to_image())
    except (av.FFmpegError, OSError) as err:
        raise DataError(path, f"cannot decode video ({err})") from None


def iter_frames(path: Path, stem: str) -> Iterator[Frame]:
    """The frames of one input file, decoded lazily (a video is never held in memory whole).

    Raises:
        DataError: the file cannot be decoded (possibly after some frames of a video were yielded).
    """
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        yield from _video_frames(path, stem)
    elif suffix in FRAME_STACK_SUFFIXES:
        yield from _stack_frames(path, stem)
    else:
        yield Frame(stem, read_image(path))


# --------------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------------


def focal_fraction(train_fx: float, focal: float | None, calib: str | Path | None) -> Callable[[int], float]:
    """A function ``W_input -> focal / W_input`` (the focal length as a fraction of the image width).

    ``train_fx`` is the checkpoint's width-normalised ``fx``; see the module docstring for the order of
    precedence. Raises ConfigError when both ``focal`` and ``calib`` are given or ``focal <= 0``, and
    DataError for an unreadable calibration file.
    """
    if focal is not None and calib is not None:
        raise ConfigError("focal", "give either focal or calib, not both")
    if focal is not None:
        if focal <= 0:
            raise ConfigError("focal", f"must be positive (pixels at the input size), got {focal}")
        return lambda width: focal / width
    if calib is not None:
        cam = load_cam_to_cam_calib(calib)
        if cam.image_size is None:
            return lambda width: cam.focal / width
        calib_fraction = cam.focal / cam.image_size[1]
        return lambda width: calib_fraction
    return lambda width: train_fx


def intrinsics_fn(
    camera: Mapping[str, float], focal: float | None, calib: str | Path | None
) -> Callable[[int, int], torch.Tensor]:
    """A function ``(H, W) -> 3x3`` intrinsics at the input size for the point clouds, with the focal
    length of :func:`focal_fraction`'s precedence: ``focal`` (square pixels, principal point at the image
    centre), ``calib`` (its ``P_rect_02`` rescaled from ``S_rect_02`` with the pixel-centre rule), or the
    training camera (``camera``: the checkpoint's normalised intrinsics)."""
    if focal is not None and calib is not None:
        raise ConfigError("focal", "give either focal or calib, not both")
    if focal is not None:
        return lambda h, w: torch.tensor(
            [[focal, 0.0, (w - 1) / 2], [0.0, focal, (h - 1) / 2], [0.0, 0.0, 1.0]], dtype=torch.float64
        )
    if calib is not None:
        cam = load_cam_to_cam_calib(calib)

        def from_calib(h: int, w: int) -> torch.Tensor:
            native = cam.image_size or (h, w)
            return torch.from_numpy(resize_intrinsics_pixel_centres(cam.K, native, (h, w)).astype(np.float64))

        return from_calib
    return lambda h, w: intrinsics_from_camera_info(camera, h, w).double()


# --------------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------------


def point_cloud(
    depth: np.ndarray, image: Image.Image, K: torch.Tensor, max_depth: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz [N,3] float32 metres, rgb [N,3] uint8)`` of the pixels with ``0 < depth <= max_depth``
    (``depth``: ``H,W`` metres at the image's size; ``K``: ``3,3`` intrinsics there), in row-major order."""
    points = backproject(torch.from_numpy(depth)[None, None].double(), K[None])[0]  # 3,H,W
    valid = (depth > 0) & (depth <= max_depth)
    xyz = points.permute(1, 2, 0).numpy()[valid].astype(np.float32)
    rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)[valid]
    return xyz, rgb


def write_ply(path: str | Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY of ``xyz [N,3]`` (float32 ``x y z``) with ``rgb [N,3]`` (uchar colours),
    written atomically."""
    if xyz.shape != rgb.shape or xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"expected two [N, 3] arrays, got {xyz.shape} and {rgb.shape}")
    vertex = np.empty(
        len(xyz), dtype=[(k, "<f4") for k in ("x", "y", "z")] + [(k, "u1") for k in ("red", "green", "blue")]
    )
    for i, k in enumerate(("x", "y", "z")):
        vertex[k] = xyz[:, i]
    for i, k in enumerate(("red", "green", "blue")):
        vertex[k] = rgb[:, i]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment undemon predict.py: metres, camera frame "
        f"(x right, y down, z forward)\nelement vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with atomic_open(path) as handle:
        handle.write(header.encode("ascii"))
        handle.write(vertex.tobytes())


def write_outputs(output: Path, stem: str, disp: np.ndarray, depth: np.ndarray, save_npy: bool) -> None:
    """Write the colour disparity PNG, the 16-bit depth PNG and optionally both ``.npy`` (``H,W`` each).

    Every file appears atomically (temp file + rename), so an interrupted run never leaves a truncated
    output that looks complete.
    """
    save_png(output / f"{stem}_disp.png", colorize(torch.from_numpy(disp)))
    write_uint16_png(output / f"{stem}_depth.png", depth)
    if save_npy:
        for name, array in (("disp", disp), ("depth", depth)):
            with atomic_open(output / f"{stem}_{name}.npy") as handle:
                np.save(handle, array.astype(np.float32))


def predict_batch(
    net: DisparityNet,
    frames: Sequence[Frame],
    size: tuple[int, int],
    device: torch.device,
    post_process: bool,
) -> list[np.ndarray]:
    """Left disparity of each frame at its own size: ``H_i,W_i`` float32 arrays (fraction of the width).

    Every frame is resized to the network ``size = (h, w)`` with the training pipeline's area filter
    (:func:`undemon.kitti.files.image_to_tensor`), so frames of any sizes share one batch; the prediction
    is resized back bilinearly (``align_corners=False``: pixels are areas, as everywhere in the project).
    The disparity is a fraction of the width, so its values need no rescaling.
    """
    images = torch.stack([image_to_tensor(frame.image, size) for frame in frames]).to(device)
    with torch.inference_mode():
        disps = predict_disparity(net, images, post_process)[:, None]  # B,1,h,w
    out = []
    for frame, disp in zip(frames, disps, strict=True):
        full = F.interpolate(
            disp[None], size=(frame.image.height, frame.image.width), mode="bilinear", align_corners=False
        )
        out.append(full[0, 0].float().cpu().numpy())
    return out


# --------------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------------


def run(
    ckpt_path: str | Path,
    input: str | Path,
    output: str | Path,
    *,
    batch_size: int = 4,
    post_process: bool = False,
    save_npy: bool = False,
    focal: float | None = None,
    calib: str | Path | None = None,
    baseline: float | None = None,
    device: Device = "auto",
    backend: str = "auto",
    precision: str = "32-true",
    progress: bool = True,
    save_ply: bool = False,
    ply_max_depth: float = 80.0,
) -> PredictResult:
    """Predict every frame of ``input`` with the checkpoint's DispNet and write the outputs to ``output``.

    Frames are resized to the network's training size (the training pipeline's area filter), batched by
    ``batch_size`` whatever their native sizes, and the disparity is resized back to each input's size
    (bilinear, ``align_corners=False``). The network runs behind ``backend`` in ``precision``
    (:func:`undemon.inference.prepare_dispnet`). See the module docstring for inputs, outputs and metric
    depth.

    Raises:
        ConfigError: invalid ``batch_size``, ``focal``, ``baseline``, ``device``, ``backend`` or
            ``precision``.
        DataError: missing input path, unreadable checkpoint or calibration file. Unreadable *frames*
            do not raise: they are logged and listed in the returned result.
    """
    if batch_size < 1:
        raise ConfigError("batch_size", f"must be at least 1, got {batch_size}")
    if baseline is not None and baseline <= 0:
        raise ConfigError("baseline", f"must be positive (metres), got {baseline}")
    if ply_max_depth <= 0:
        raise ConfigError("ply_max_depth", f"must be positive (metres), got {ply_max_depth}")
    torch_device = resolve_device(device)
    files = list_inputs(input)
    dispnet, hparams = build_dispnet(ckpt_path)
    size = (int(hparams["height"]), int(hparams["width"]))
    net = prepare_dispnet(dispnet, torch_device, backend, precision)
    camera = hparams["camera"]
    to_fraction = focal_fraction(float(camera["fx"]), focal, calib)
    to_intrinsics = intrinsics_fn(camera, focal, calib)
    stereo_baseline = float(camera["baseline"]) if baseline is None else baseline
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)

    result = PredictResult()
    pending: list[Frame] = []
    # A folder's length is known; a video's frame count is not (rich then shows an indeterminate bar).
    total = len(files) if all(p.suffix.lower() in IMAGE_SUFFIXES for p in files) else None
    with Progress(disable=not progress) as bar:
        task = bar.add_task("predicting", total=total)

        def flush() -> None:
            for frame, disp in zip(
                pending, predict_batch(net, pending, size, torch_device, post_process), strict=True
            ):
                depth = disp_to_depth(
                    torch.from_numpy(disp),
                    to_fraction(frame.image.width),
                    stereo_baseline,
                    width=1,
                    zero_disparity="no_depth",
                ).numpy()
                write_outputs(output, frame.name, disp, depth, save_npy)
                if save_ply:
                    K = to_intrinsics(frame.image.height, frame.image.width)
                    write_ply(
                        output / f"{frame.name}.ply", *point_cloud(depth, frame.image, K, ply_max_depth)
                    )
                result.written.append(frame.name)
                bar.advance(task)
            pending.clear()

        for path, stem in zip(files, output_stems(files), strict=True):
            try:
                for frame in iter_frames(path, stem):
                    pending.append(frame)
                    if len(pending) == batch_size:
                        flush()
            except DataError as err:
                log.warning("skipped %s", err)
                result.failed[path.name] = err.reason
                if total is not None:
                    bar.advance(task)
        if pending:
            flush()
    return result
