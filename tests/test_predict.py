"""predict.py and undemon.checkpoint: inputs of any size, metric depth, failures named, safe loading."""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import subprocess
import sys
import types
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from undemon.checkpoint import build_dispnet, build_posenet, load_checkpoint
from undemon.errors import ConfigError, DataError
from undemon.kitti.files import encode_uint16
from undemon.nets import DISNet, DispNet, PoseNet
from undemon.predict import run

HEIGHT, WIDTH = 64, 128
CAMERA = {"fx": 0.58, "fy": 1.93, "cx": 0.5, "cy": 0.5, "baseline": 0.54}
MAX_DISP = 0.3
# (H, W) of the test inputs: wider than the net, exactly the net size, and KITTI's native size.
SIZES = {"a": (100, 300), "b": (HEIGHT, WIDTH), "c": (375, 1242)}


class NotATensor:
    """Stands for any object a malicious checkpoint could smuggle in through pickle."""


def write_checkpoint(path: Path, nets: tuple[str, ...], seed: int = 0) -> DispNet:
    """A checkpoint in the layout undemon.model writes (see undemon.checkpoint); returns its DispNet."""
    torch.manual_seed(seed)
    # Random output biases (not the constant init) so that the disparity varies across the image.
    dispnet = DispNet(max_disp=MAX_DISP)
    for head in dispnet.heads():
        torch.nn.init.normal_(head.bias, mean=-2.0, std=0.5)
    modules = {"dispnet": dispnet, "disnet": DISNet(), "posenet": PoseNet(3, HEIGHT, WIDTH)}
    state_dict = {
        f"{name}.{key}": value for name in nets for key, value in modules[name].state_dict().items()
    }
    model = {
        "name": "+".join(nets),
        "nets": list(nets),
        "max_disp": MAX_DISP,
        "init_disp": 0.03,
        "pose_scale": 0.1,
    }
    hparams = {"height": HEIGHT, "width": WIDTH, "num_frames": 3, "model": model, "camera": CAMERA}
    torch.save({"state_dict": state_dict, "hyper_parameters": hparams}, path)
    return dispnet.eval()


@pytest.fixture(scope="module")
def ckpt_d(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DispNet]:
    path = tmp_path_factory.mktemp("ckpt") / "d.ckpt"
    return path, write_checkpoint(path, ("dispnet",))


@pytest.fixture(scope="module")
def ckpt_full(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ckpt") / "d_dis_p.ckpt"
    write_checkpoint(path, ("dispnet", "disnet", "posenet"), seed=1)
    return path


def write_image(path: Path, height: int, width: int, seed: int = 0) -> None:
    """A smooth random RGB image (smooth so that the area resize is not dominated by aliasing)."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (8, 16, 3), dtype=np.uint8)
    image = Image.fromarray(coarse).resize((width, height), Image.Resampling.BILINEAR)
    image.save(path)


@pytest.fixture(scope="module")
def image_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("images")
    for seed, (name, (h, w)) in enumerate(SIZES.items()):
        write_image(folder / f"{name}.png", h, w, seed)
    (folder / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    (folder / "notes.txt").write_text("not an image, ignored")
    return folder


def reference_disparity(net: DispNet, image: np.ndarray) -> np.ndarray:
    """The net's finest left disparity for an image already at the network size: ``H,W``."""
    x = torch.from_numpy(np.array(image)).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        return net(x)[0][0, 0].numpy()


def test_folder_with_mixed_sizes_and_a_corrupt_file(
    ckpt_d: tuple[Path, DispNet], image_folder: Path, tmp_path: Path, repo_root: Path
) -> None:
    out = tmp_path / "out"
    cmd = [sys.executable, "predict.py", f"ckpt_path={ckpt_d[0]}", f"input={image_folder}", f"output={out}"]
    proc = subprocess.run(
        [*cmd, "batch_size=2", "save_npy=true", "progress=false"],
        cwd=repo_root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 1, log
    assert "3 ok, 1 failed: bad.png" in log
    assert "bad.png: corrupt or truncated image" in log

    for name, (h, w) in SIZES.items():
        disp_png = Image.open(out / f"{name}_disp.png")
        assert disp_png.mode == "RGB" and disp_png.size == (w, h)
        depth_png = Image.open(out / f"{name}_depth.png")
        assert depth_png.mode == "I;16" and depth_png.size == (w, h)
        disp = np.load(out / f"{name}_disp.npy")
        depth = np.load(out / f"{name}_depth.npy")
        assert disp.dtype == depth.dtype == np.float32 and disp.shape == depth.shape == (h, w)
        assert 0 < disp.min() and disp.max() < MAX_DISP
        # Default focal = training fx (fraction of the width) x W_input, so depth = fx·B / disp.
        np.testing.assert_allclose(depth, CAMERA["fx"] * w * CAMERA["baseline"] / (disp * w), rtol=1e-5)
        encoded = np.asarray(depth_png, dtype=np.float64)
        in_range = depth < 255.0
        assert in_range.any()
        np.testing.assert_allclose(encoded[in_range] / 256.0, depth[in_range], atol=0.5 / 256 + 1e-6)
        assert np.all(encoded[~in_range] == 65535)
    assert not (out / "bad_disp.png").exists()
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".") and p.is_file()) == []

    # At the network size no resizing happens: the saved disparity is the net's channel 0, unscaled.
    b = np.asarray(Image.open(image_folder / "b.png"))
    np.testing.assert_allclose(np.load(out / "b_disp.npy"), reference_disparity(ckpt_d[1], b), atol=1e-6)


def test_batch_size_does_not_change_predictions(
    ckpt_d: tuple[Path, DispNet], image_folder: Path, tmp_path: Path
) -> None:
    one = run(ckpt_d[0], image_folder, tmp_path / "one", batch_size=1, save_npy=True, progress=False)
    three = run(ckpt_d[0], image_folder, tmp_path / "three", batch_size=3, save_npy=True, progress=False)
    assert one.written == three.written == ["a", "b", "c"]
    assert list(one.failed) == ["bad.png"]
    for name in SIZES:
        np.testing.assert_allclose(
            np.load(tmp_path / "one" / f"{name}_disp.npy"),
            np.load(tmp_path / "three" / f"{name}_disp.npy"),
            atol=1e-6,
        )


def test_single_image_and_post_processing(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    write_image(tmp_path / "frame.jpg", HEIGHT, WIDTH)
    image = np.asarray(Image.open(tmp_path / "frame.jpg"))  # what the decoder gives back (lossy JPEG)
    result = run(
        ckpt_d[0], tmp_path / "frame.jpg", tmp_path / "out", post_process=True, save_npy=True, progress=False
    )
    assert result.written == ["frame"] and not result.failed
    disp = np.load(tmp_path / "out" / "frame_disp.npy")

    direct = reference_disparity(ckpt_d[1], image)
    mirrored = reference_disparity(ckpt_d[1], image[:, ::-1].copy())[:, ::-1]
    left = int(0.05 * WIDTH)  # the left 5 % come from the mirrored prediction, the right 5 % direct
    np.testing.assert_allclose(disp[:, :left], mirrored[:, :left], atol=1e-5)
    np.testing.assert_allclose(disp[:, -left:], direct[:, -left:], atol=1e-5)
    mid = slice(int(0.1 * WIDTH) + 1, int(0.9 * WIDTH) - 1)
    np.testing.assert_allclose(disp[:, mid], 0.5 * (direct + mirrored)[:, mid], atol=1e-5)


def test_focal_calib_and_baseline_options(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    write_image(tmp_path / "img.png", 100, 300)
    calib = tmp_path / "calib_cam_to_cam.txt"
    p_rect = "721.5 0 609.6 0 0 721.5 172.9 0 0 0 1 0"
    calib.write_text(
        f"S_rect_02: 1242 375\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: {p_rect}\nP_rect_03: {p_rect}\n"
    )

    def depth_over_disp(**options: object) -> float:
        out = tmp_path / str(len(list(tmp_path.iterdir())))
        run(ckpt_d[0], tmp_path / "img.png", out, save_npy=True, progress=False, **options)  # type: ignore[arg-type]
        return float(np.median(np.load(out / "img_depth.npy") * np.load(out / "img_disp.npy")))

    b = CAMERA["baseline"]
    assert depth_over_disp(focal=150.0) == pytest.approx(150.0 / 300 * b, rel=1e-5)
    assert depth_over_disp(calib=calib) == pytest.approx(721.5 / 1242 * b, rel=1e-5)
    assert depth_over_disp(baseline=2 * b) == pytest.approx(CAMERA["fx"] * 2 * b, rel=1e-5)
    with pytest.raises(ConfigError, match="focal"):
        run(ckpt_d[0], tmp_path / "img.png", tmp_path / "x", focal=100.0, calib=calib)


def test_multi_frame_gif_names_each_frame(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    frames = [Image.fromarray(np.full((40, 80, 3), 60 * i, dtype=np.uint8)) for i in range(3)]
    frames[0].save(tmp_path / "clip.gif", save_all=True, append_images=frames[1:])
    result = run(ckpt_d[0], tmp_path / "clip.gif", tmp_path / "out", progress=False)
    assert result.written == ["clip_000000", "clip_000001", "clip_000002"]
    assert Image.open(tmp_path / "out" / "clip_000002_depth.png").size == (80, 40)


def test_missing_input_and_missing_video_backend_are_clear(
    ckpt_d: tuple[Path, DispNet], tmp_path: Path
) -> None:
    with pytest.raises(DataError, match=r"nothere\.png: input not found"):
        run(ckpt_d[0], tmp_path / "nothere.png", tmp_path / "out")
    with pytest.raises(DataError, match="folder holds no images"):
        run(ckpt_d[0], tmp_path, tmp_path / "out")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DataError, match=r"unsupported input type '\.txt'"):
        run(ckpt_d[0], tmp_path / "notes.txt", tmp_path / "out")
    if importlib.util.find_spec("av") is None:
        (tmp_path / "drive.mp4").write_bytes(b"")
        with pytest.raises(DataError, match=r"drive\.mp4: reading videos needs .*pip install 'av>=14'"):
            run(ckpt_d[0], tmp_path / "drive.mp4", tmp_path / "out")


class FakeAv(types.ModuleType):
    """The slice of PyAV that predict uses (``av.open(path).decode(video=0)`` -> frames with
    ``to_image()``, ``av.FFmpegError``), decoding ``frames`` and then failing if ``broken``."""

    class FFmpegError(Exception):
        pass

    def __init__(self, frames: list[Image.Image], broken: bool) -> None:
        super().__init__("av")
        self.__spec__ = importlib.machinery.ModuleSpec("av", None)
        self.frames, self.broken = frames, broken

    @contextlib.contextmanager
    def open(self, path: str) -> Iterator[types.SimpleNamespace]:
        def decode(video: int) -> Iterator[types.SimpleNamespace]:
            assert video == 0
            for frame in self.frames:
                yield types.SimpleNamespace(to_image=lambda f=frame: f)
            if self.broken:
                raise self.FFmpegError("Invalid data found when processing input")

        yield types.SimpleNamespace(decode=decode)


def test_video_frames_are_named_and_a_broken_video_is_reported(
    ckpt_d: tuple[Path, DispNet], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = [Image.fromarray(np.full((48, 96, 3), 80 * i, dtype=np.uint8)) for i in range(3)]
    (tmp_path / "drive.mp4").write_bytes(b"")
    monkeypatch.setitem(sys.modules, "av", FakeAv(frames, broken=False))
    result = run(ckpt_d[0], tmp_path / "drive.mp4", tmp_path / "ok", batch_size=2, progress=False)
    assert result.written == ["drive_000000", "drive_000001", "drive_000002"] and not result.failed
    assert Image.open(tmp_path / "ok" / "drive_000001_depth.png").size == (96, 48)

    monkeypatch.setitem(sys.modules, "av", FakeAv(frames[:2], broken=True))
    result = run(ckpt_d[0], tmp_path / "drive.mp4", tmp_path / "broken", progress=False)
    assert result.written == ["drive_000000", "drive_000001"]
    assert result.failed == {"drive.mp4": "cannot decode video (Invalid data found when processing input)"}


def _write_video(path: Path, frames: list[np.ndarray], codec: str, pix_fmt: str) -> None:
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=10)
        stream.height, stream.width = frames[0].shape[:2]
        stream.pix_fmt = pix_fmt
        for frame in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode())  # flush the encoder


def test_a_real_video_through_pyav(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    """A generated video, encoded and decoded by PyAV: every frame predicted, named by its index, exactly
    as the same frame given as a PNG (FFV1 in RGB is lossless, so the decoder must return the pixels)."""
    pytest.importorskip("av")
    (tmp_path / "png").mkdir()
    frames = []
    for seed in range(5):
        write_image(tmp_path / "png" / f"frame{seed}.png", 48, 96, seed)
        frames.append(np.asarray(Image.open(tmp_path / "png" / f"frame{seed}.png").convert("RGB")))
    _write_video(tmp_path / "drive.mkv", frames, "ffv1", "bgr0")
    # The same batches of two in both runs, so the same floating-point operations.
    result = run(
        ckpt_d[0], tmp_path / "drive.mkv", tmp_path / "video", batch_size=2, save_npy=True, progress=False
    )
    assert result.written == [f"drive_{i:06d}" for i in range(5)] and not result.failed
    run(ckpt_d[0], tmp_path / "png", tmp_path / "from_png", batch_size=2, save_npy=True, progress=False)
    for i in range(5):
        np.testing.assert_array_equal(
            np.load(tmp_path / "video" / f"drive_{i:06d}_disp.npy"),
            np.load(tmp_path / "from_png" / f"frame{i}_disp.npy"),
        )
        assert Image.open(tmp_path / "video" / f"drive_{i:06d}_depth.png").size == (96, 48)

    # An MP4 cut short loses its index (the moov atom is written last): reported by name, nothing written.
    _write_video(tmp_path / "cut.mp4", frames, "mpeg4", "yuv420p")
    data = (tmp_path / "cut.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    result = run(ckpt_d[0], tmp_path / "cut.mp4", tmp_path / "cut", progress=False)
    assert result.written == [] and list(result.failed) == ["cut.mp4"]
    assert result.failed["cut.mp4"].startswith("cannot decode video (")
    assert not list((tmp_path / "cut").glob("*.png"))


def test_bad_options_name_the_key(ckpt_d: tuple[Path, DispNet], image_folder: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="batch_size"):
        run(ckpt_d[0], image_folder, tmp_path, batch_size=0)
    with pytest.raises(ConfigError, match="baseline"):
        run(ckpt_d[0], image_folder, tmp_path, baseline=-1.0)
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="device"):
            run(ckpt_d[0], image_folder, tmp_path, device="cuda")


def test_depth_png_encoding() -> None:
    depth = np.array([0.0, 1e-4, 1.0, 10.5, 300.0], dtype=np.float32)
    np.testing.assert_array_equal(encode_uint16(depth), [0, 1, 256, 2688, 65535])


# --------------------------------------------------------------------------------------------------
# undemon.checkpoint
# --------------------------------------------------------------------------------------------------


def test_every_ablation_loads_for_prediction(
    ckpt_d: tuple[Path, DispNet], ckpt_full: Path, tmp_path: Path
) -> None:
    x = torch.rand(1, 3, HEIGHT, WIDTH)
    net, hparams = build_dispnet(ckpt_d[0])
    assert not net.training and hparams["camera"] == CAMERA
    with torch.no_grad():
        torch.testing.assert_close(net(x)[0], ckpt_d[1](x)[0])

    full, _ = build_dispnet(ckpt_full)
    pose, _ = build_posenet(ckpt_full)
    assert not pose.training
    assert pose(torch.rand(1, 9, HEIGHT, WIDTH)).shape == (1, 2, 6)
    with torch.no_grad():  # another seed: the weights really come from the file
        assert not torch.allclose(full(x)[0], ckpt_d[1](x)[0])
    with pytest.raises(DataError, match=r"no 'posenet\.\*' weights"):
        build_posenet(ckpt_d[0])
    write_image(tmp_path / "img.png", 50, 120)
    assert run(ckpt_full, tmp_path / "img.png", tmp_path / "out", progress=False).written == ["img"]


def test_weights_only_refuses_pickled_objects(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    state_dict, hparams = load_checkpoint(ckpt_d[0])
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": state_dict, "hyper_parameters": {**hparams, "extra": NotATensor()}}, evil)
    with pytest.raises(DataError, match=r"evil\.ckpt: refused to load: .*NotATensor.*weights_only=True"):
        load_checkpoint(evil)


def test_unusable_checkpoints_are_named(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"missing\.ckpt: checkpoint not found"):
        load_checkpoint(tmp_path / "missing.ckpt")
    for garbage in (b"\x00garbage", b"hello world"):  # two failure paths inside torch.load
        (tmp_path / "garbage.ckpt").write_bytes(garbage)
        with pytest.raises(DataError, match=r"garbage\.ckpt: not a readable PyTorch checkpoint"):
            load_checkpoint(tmp_path / "garbage.ckpt")
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(ckpt_d[0].read_bytes()[:100_000])
    with pytest.raises(DataError, match=r"truncated\.ckpt: not a readable PyTorch checkpoint"):
        load_checkpoint(truncated)

    state_dict, hparams = load_checkpoint(ckpt_d[0])
    no_camera = tmp_path / "no_camera.ckpt"
    torch.save(
        {"state_dict": state_dict, "hyper_parameters": {k: v for k, v in hparams.items() if k != "camera"}},
        no_camera,
    )
    with pytest.raises(DataError, match="hyper_parameters lack 'camera'"):
        load_checkpoint(no_camera)
    wrong_net = tmp_path / "wrong_net.ckpt"
    weights = {f"dispnet.{k}": v for k, v in PoseNet(2, HEIGHT, WIDTH).state_dict().items()}
    torch.save({"state_dict": weights, "hyper_parameters": hparams}, wrong_net)
    with pytest.raises(DataError, match=r"'dispnet\.\*' weights do not fit DispNet"):
        build_dispnet(wrong_net)


# --------------------------------------------------------------------------------------------------
# Real checkpoints written by train.py
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke_checkpoints(
    tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory, repo_root: Path
) -> dict[str, Path]:
    """``last.ckpt`` of a two-step ``experiment=smoke`` run of ``model=d`` and of ``model=d_dis_p``."""
    runs = tmp_path_factory.mktemp("smoke_runs")
    checkpoints = {}
    for model in ("d", "d_dis_p"):
        overrides = [
            "experiment=smoke",
            f"model={model}",
            f"data.root={tiny_dataset}",
            f"hydra.run.dir={runs / model}",
            "trainer.max_steps=2",
            "trainer.val_check_interval=2",
            "test=false",
            "callbacks.image_grids=null",
        ]
        proc = subprocess.run(
            [sys.executable, "train.py", *overrides],
            cwd=repo_root,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        checkpoints[model] = runs / model / "checkpoints" / "last.ckpt"
    return checkpoints


@pytest.mark.slow
@pytest.mark.parametrize("model", ["d", "d_dis_p"])
def test_real_smoke_checkpoints_load_safely_and_predict(
    smoke_checkpoints: dict[str, Path], model: str, tmp_path: Path
) -> None:
    path = smoke_checkpoints[model]
    state_dict, hparams = load_checkpoint(path)  # weights_only=True on everything Lightning stored
    prefixes = {key.split(".", 1)[0] for key in state_dict}
    assert prefixes == ({"dispnet"} if model == "d" else {"dispnet", "disnet", "posenet"})
    assert (hparams["height"], hparams["width"]) == (HEIGHT, WIDTH)

    write_image(tmp_path / "img.png", 70, 230)
    result = run(path, tmp_path / "img.png", tmp_path / "out", save_npy=True, progress=False)
    assert result.written == ["img"] and not result.failed
    disp, depth = np.load(tmp_path / "out" / "img_disp.npy"), np.load(tmp_path / "out" / "img_depth.npy")
    assert disp.shape == (70, 230)
    camera = hparams["camera"]
    np.testing.assert_allclose(depth, camera["fx"] * camera["baseline"] / disp, rtol=1e-5)
    if model == "d_dis_p":
        posenet, _ = build_posenet(path)
        assert posenet(torch.rand(1, 3 * hparams["num_frames"], HEIGHT, WIDTH)).shape == (1, 2, 6)
    else:
        with pytest.raises(DataError, match="no 'posenet"):
            build_posenet(path)


# --------------------------------------------------------------------------------------------------
# Point clouds (save_ply)
# --------------------------------------------------------------------------------------------------


def read_ply(path: Path) -> tuple[list[str], np.ndarray]:
    """Header lines and vertices of a binary little-endian PLY written by predict.py."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    count = int(next(line.split()[2] for line in header if line.startswith("element vertex")))
    dtype = [(k, "<f4") for k in ("x", "y", "z")] + [(k, "u1") for k in ("red", "green", "blue")]
    vertices = np.frombuffer(data[end:], dtype=dtype)
    assert len(vertices) == count
    return header, vertices


def test_point_cloud_is_the_metric_depth_back_projected(ckpt_d: tuple[Path, DispNet], tmp_path: Path) -> None:
    """Every valid pixel once, with the input's colour, at z = the depth PNG's depth and x, y from the
    training intrinsics at the input size; sky/far pixels beyond ply_max_depth are left out."""
    from undemon.kitti.files import read_uint16_png

    height, width = 96, 320
    write_image(tmp_path / "img.png", height, width, seed=3)
    out = tmp_path / "out"
    run(ckpt_d[0], tmp_path / "img.png", out, save_ply=True, save_npy=True, progress=False, ply_max_depth=1e6)
    header, vertices = read_ply(out / "img.ply")
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    depth = np.load(out / "img_depth.npy")
    valid = depth > 0
    assert len(vertices) == valid.sum() > 0
    np.testing.assert_allclose(vertices["z"], depth[valid], rtol=1e-6)
    np.testing.assert_allclose(read_uint16_png(out / "img_depth.png")[valid], depth[valid], atol=1 / 256)
    v, u = np.nonzero(valid)
    fx, fy = CAMERA["fx"] * width, CAMERA["fy"] * height
    cx, cy = CAMERA["cx"] * width - 0.5, CAMERA["cy"] * height - 0.5
    np.testing.assert_allclose(vertices["x"], (u - cx) * depth[valid] / fx, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(vertices["y"], (v - cy) * depth[valid] / fy, rtol=1e-4, atol=1e-4)
    rgb = np.asarray(Image.open(tmp_path / "img.png").convert("RGB"))[valid]
    assert (np.stack([vertices[c] for c in ("red", "green", "blue")], axis=1) == rgb).all()
    # A depth cap leaves the farther points out; no temp file is left behind.
    run(
        ckpt_d[0], tmp_path / "img.png", tmp_path / "capped", save_ply=True, progress=False, ply_max_depth=5.0
    )
    _, capped = read_ply(tmp_path / "capped" / "img.ply")
    assert len(capped) == ((depth > 0) & (depth <= 5.0)).sum() < len(vertices)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_point_cloud_with_a_given_focal_uses_square_pixels(
    ckpt_d: tuple[Path, DispNet], tmp_path: Path
) -> None:
    write_image(tmp_path / "img.png", 64, 128, seed=4)
    run(
        ckpt_d[0],
        tmp_path / "img.png",
        tmp_path / "o",
        save_ply=True,
        save_npy=True,
        focal=100.0,
        progress=False,
    )
    _, vertices = read_ply(tmp_path / "o" / "img.ply")
    depth = np.load(tmp_path / "o" / "img_depth.npy")
    v, u = np.nonzero((depth > 0) & (depth <= 80.0))
    np.testing.assert_allclose(vertices["x"], (u - 63.5) * vertices["z"] / 100.0, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(vertices["y"], (v - 31.5) * vertices["z"] / 100.0, rtol=1e-4, atol=1e-4)
    with pytest.raises(ConfigError, match="ply_max_depth"):
        run(ckpt_d[0], tmp_path / "img.png", tmp_path / "x", save_ply=True, ply_max_depth=0.0, progress=False)


@pytest.mark.slow
def test_predict_py_writes_point_clouds(
    ckpt_d: tuple[Path, DispNet], image_folder: Path, tmp_path: Path, repo_root: Path
) -> None:
    """``python predict.py ckpt_path=C input=DIR output=OUT save_ply=true`` (the corrupt file is reported)."""
    out = tmp_path / "out"
    done = subprocess.run(
        [
            sys.executable,
            str(repo_root / "predict.py"),
            f"ckpt_path={ckpt_d[0]}",
            f"input={image_folder}",
            f"output={out}",
            "save_ply=true",
            "progress=false",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr  # bad.png
    for name in SIZES:
        header, vertices = read_ply(out / f"{name}.ply")
        assert len(vertices) > 0 and "property uchar red" in header
    assert not (out / "bad.ply").exists()
