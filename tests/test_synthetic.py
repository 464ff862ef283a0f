"""Acceptance tests of the synthetic KITTI-format world (issue 3, parts 1-2).

Files are read back with PIL/numpy and a tiny calib parser written here, never with the generator's own
code, so a writer bug cannot cancel out against a matching reader bug.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from undemon.cli.synth import main as synth_main
from undemon.errors import DataError
from undemon.kitti.files import write_uint16_png
from undemon.synth import writer
from undemon.synth.drives import sequence_world
from undemon.synth.planner import PRESETS
from undemon.synth.renderer import render_frame
from undemon.synth.rig import Rig, make_rig
from undemon.synth.scene import Boxes, Road, World
from undemon.synth.writer import generate, read_manifest

# --------------------------------------------------------------------------------------------------
# Independent readers
# --------------------------------------------------------------------------------------------------


def parse_calib(path: Path) -> dict[str, np.ndarray | str]:
    """``key: v1 v2 ...`` lines; values that are not all floats stay strings (like calib_time)."""
    out: dict[str, np.ndarray | str] = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(":")
        try:
            out[key] = np.array([float(v) for v in value.split()])
        except ValueError:
            out[key] = value.strip()
    return out


def read_png(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path))


def read_rgb(path: Path) -> np.ndarray:
    image = Image.open(path)
    assert image.mode == "RGB", path
    return np.asarray(image, dtype=np.float32) / 255.0


def read_uint16(path: Path) -> np.ndarray:
    raw = read_png(path)
    assert raw.dtype in (np.uint16, np.int32), (path, raw.dtype)
    return raw.astype(np.float64) / 256.0


def sample_rows(image: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear sample of image (H,W,C) at column x (H,W) of the same row; returns (values, inside)."""
    height, width = x.shape
    x0 = np.floor(x)
    w = (x - x0)[..., None]
    inside = (x0 >= 0) & (x0 + 1 <= width - 1)
    i0 = np.clip(x0, 0, width - 1).astype(np.int64)
    i1 = np.clip(x0 + 1, 0, width - 1).astype(np.int64)
    rows = np.arange(height)[:, None]
    return image[rows, i0] * (1 - w) + image[rows, i1] * w, inside


def split_lines(path: Path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines()]


def load_rig(root: Path) -> Rig:
    """The rig a generated world was rendered with (its native size is in the manifest)."""
    height, width = read_manifest(root)["native_size"]
    return make_rig(height, width)


def drives(root: Path) -> list[Path]:
    return sorted(root.glob("raw/*/*_sync"))


# --------------------------------------------------------------------------------------------------
# Geometry and photometry
# --------------------------------------------------------------------------------------------------


def _lands_on_depth(depth: np.ndarray, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Whether camera depths w (M,) land within 1 % on the depth map (H,W) at sub-pixel positions (0-based
    x, y): where the 4 surrounding pixels see one smooth surface, against their bilinear interpolation of
    1/depth (exact on planes); where they straddle a depth edge (> 20 % apart, or sky), against any of
    them, since the point may belong to either side."""
    height, width = depth.shape
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    ok = (x0 >= 0) & (x0 + 1 < width) & (y0 >= 0) & (y0 + 1 < height)
    x0, y0 = np.clip(x0, 0, width - 2), np.clip(y0, 0, height - 2)
    wx, wy = x - x0, y - y0
    corners = np.stack([depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]])
    weights = np.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy])
    smooth = (corners.min(0) > 0) & (corners.max(0) < 1.2 * corners.min(0))
    interpolated = 1.0 / np.sum(weights / np.maximum(corners, 1e-9), axis=0)
    close = np.where(
        smooth, np.abs(interpolated - w) <= 0.01 * w, np.any(np.abs(corners - w) <= 0.01 * w, axis=0)
    )
    return ok & close


def test_lidar_projects_onto_dense_depth(tiny_dataset: Path) -> None:
    """The KITTI recipe (P_rect_02·R_rect_00·Tr_velo_to_cam, LiDAR x >= 0, pixel round(u) - 1) puts the
    written LiDAR points on the written dense depth: camera depth w within 1 % for >= 95 % of the points.

    Two readings of "at that pixel": (a) the depth at the exact projection (u - 1, v - 1), see
    `_lands_on_depth`, which any pixel-convention error breaks; (b) the recipe's rounded pixel itself,
    for the points where 1 % is resolvable at this resolution, i.e. the depth changes by < 1 % to the
    neighbouring pixels (near the horizon one pixel row of ground spans several % of depth at any
    practical resolution).
    """
    exact_ok = recipe_ok = recipe_n = total = 0
    for drive in drives(tiny_dataset):
        cam = parse_calib(drive.parent / "calib_cam_to_cam.txt")
        velo = parse_calib(drive.parent / "calib_velo_to_cam.txt")
        tr = np.eye(4)
        tr[:3, :3] = velo["R"].reshape(3, 3)
        tr[:3, 3] = velo["T"]
        r_rect = np.eye(4)
        r_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
        projection = cam["P_rect_02"].reshape(3, 4) @ r_rect @ tr
        for scan_path in sorted((drive / "velodyne_points" / "data").glob("*.bin")):
            points = np.fromfile(scan_path, dtype="<f4").reshape(-1, 4)
            assert np.all((points[:, 3] >= 0) & (points[:, 3] <= 1))
            assert np.linalg.norm(points[:, :3], axis=1).max() < 120.0
            points = points[points[:, 0] >= 0]
            uvw = np.c_[points[:, :3], np.ones(len(points))] @ projection.T
            uf, vf = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
            u, v = np.round(uf).astype(int) - 1, np.round(vf).astype(int) - 1
            gt = read_uint16(drive / "proj_depth" / "groundtruth" / "image_02" / f"{scan_path.stem}.png")
            height, width = gt.shape
            inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
            w, u, v, uf, vf = uvw[inside, 2], u[inside], v[inside], uf[inside], vf[inside]
            total += len(w)
            exact_ok += int(np.sum(_lands_on_depth(gt, uf - 1, vf - 1, w)))
            at_pixel = gt[v, u]
            neighbours = np.stack(
                [
                    gt[np.clip(v + dv, 0, height - 1), np.clip(u + du, 0, width - 1)]
                    for du, dv in ((-1, 0), (1, 0), (0, -1), (0, 1))
                ]
            )
            resolvable = np.all(np.abs(neighbours - at_pixel) < 0.01 * at_pixel, axis=0)
            recipe_n += int(resolvable.sum())
            recipe_ok += int(np.sum(resolvable & (np.abs(at_pixel - w) <= 0.01 * w)))
    assert total > 3000, "too few LiDAR points fall into the images"
    assert exact_ok / total >= 0.95, f"only {exact_ok / total:.3f} of the points agree within 1 %"
    assert recipe_n > 0.2 * total
    assert recipe_ok / recipe_n >= 0.95, f"only {recipe_ok / recipe_n:.3f} agree at the recipe's pixel"


def test_lidar_has_64_beams_between_plus2_and_minus24_8_degrees(tiny_dataset: Path) -> None:
    scan = next(iter(sorted(drives(tiny_dataset)[0].glob("velodyne_points/data/*.bin"))))
    points = np.fromfile(scan, dtype="<f4").reshape(-1, 4).astype(np.float64)
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    assert elevation.max() <= 2.0 + 1e-3 and elevation.min() >= -24.8 - 1e-3
    rings = np.unique(np.round((2.0 - elevation) / (26.8 / 63)))
    assert 40 <= len(rings) <= 64  # the upmost beams see the sky above low buildings: no return there


def test_uint16_png_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    disparity = rng.uniform(0.01, 250.0, (17, 23))
    disparity[0, :5] = 0.0
    disparity[1, :3] = (np.nan, np.inf, -2.0)
    path = tmp_path / "disp.png"
    write_uint16_png(path, disparity)
    raw = read_png(path)
    assert raw.dtype == np.uint16 or raw.max() <= 65535
    back = raw.astype(np.float64) / 256.0
    valid = np.isfinite(disparity) & (disparity > 0)
    assert np.all(back[~valid] == 0)
    assert np.all(back[valid] > 0)  # tiny valid values stay valid
    assert np.abs(back[valid] - disparity[valid]).max() <= 1 / 256
    # Depth: metres up to the top of the range, clipped there.
    depth = np.array([[1.0, 80.25, 255.99, 400.0]])
    write_uint16_png(path, depth)
    assert np.allclose(read_uint16(path), [[1.0, 80.25, 255.98828125, 65535 / 256]], atol=1 / 256)


def _mean_abs(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(np.abs(a - b)[mask].mean())


def test_kitti_stereo_pairs_agree_when_warped_with_ground_truth_disparity(tiny_dataset: Path) -> None:
    training = tiny_dataset / "kitti_stereo" / "training"
    occluded = 0
    for disp_path in sorted((training / "disp_noc_0").glob("*.png")):
        left, right = (
            read_rgb(training / "image_2" / disp_path.name),
            read_rgb(training / "image_3" / disp_path.name),
        )
        noc, occ = read_uint16(disp_path), read_uint16(training / "disp_occ_0" / disp_path.name)
        assert np.all((noc == 0) | (noc == occ)), "noc must be a subset of occ"
        assert (noc > 0).mean() > 0.4
        occluded += int(np.sum(occ > noc))
        x = np.arange(left.shape[1])[None, :] - noc
        warped, inside = sample_rows(right, x)
        valid = (noc > 0) & inside
        assert _mean_abs(left, warped, valid) < 0.3 * _mean_abs(left, right, valid)
    assert occluded > 0


def test_raw_views_agree_when_warped_with_dense_depth(tiny_dataset: Path) -> None:
    rig = load_rig(tiny_dataset)
    for drive in drives(tiny_dataset):
        for left_path in sorted((drive / "image_02" / "data").glob("*.png"))[:2]:
            gt = drive / "proj_depth" / "groundtruth"
            depth_l, depth_r = (
                read_uint16(gt / "image_02" / left_path.name),
                read_uint16(gt / "image_03" / left_path.name),
            )
            left, right = read_rgb(left_path), read_rgb(drive / "image_03" / "data" / left_path.name)
            disp = np.where(depth_l > 0, rig.fx * rig.baseline / np.maximum(depth_l, 1e-3), 0.0)
            x = np.arange(left.shape[1])[None, :] - disp
            warped, inside = sample_rows(right, x)
            # Not occluded: the right view sees the same depth at the matching pixel.
            z_match, _ = sample_rows(depth_r[..., None], x)
            visible = np.abs(z_match[..., 0] - depth_l) < 0.03 * depth_l
            valid = (depth_l > 0) & inside & visible
            assert valid.mean() > 0.4
            assert _mean_abs(left, warped, valid) < 0.3 * _mean_abs(left, right, valid)


def test_next_frame_agrees_when_warped_with_depth_and_odometry_pose(tiny_dataset: Path) -> None:
    """Frame t+1 of odometry sequence 09 warped into frame t with the written pose, the written P2 and
    the depth rendered at the written pose matches frame t."""
    odometry = tiny_dataset / "odometry"
    seq = odometry / "sequences" / "09"
    p2 = parse_calib(seq / "calib.txt")["P2"].reshape(3, 4)
    K = p2[:, :3].copy()
    K[:2, 2] -= 1.0  # the written P follows KITTI's 1-based pixel centres
    cam2_from_cam0 = np.eye(4)
    cam2_from_cam0[:3, 3] = np.linalg.solve(p2[:, :3], p2[:, 3])
    poses = np.loadtxt(odometry / "poses" / "09.txt").reshape(-1, 3, 4)
    poses = np.concatenate([poses, np.tile([[[0, 0, 0, 1.0]]], (len(poses), 1, 1))], axis=1)
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    world, world_poses = sequence_world(manifest["seed"], "odometry", 9, len(poses))
    rig = load_rig(tiny_dataset)
    t = 2
    _, depth = render_frame(world, world_poses[t] @ np.linalg.inv(cam2_from_cam0), rig)
    target = read_rgb(seq / "image_2" / f"{t:06d}.png")
    source = read_rgb(seq / "image_2" / f"{t + 1:06d}.png")
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    points = rays * np.where(np.isfinite(depth), depth, 1e4)[..., None]
    # Camera 2 at t -> camera 0 at t -> camera 0 at t+1 -> camera 2 at t+1.
    motion = cam2_from_cam0 @ np.linalg.inv(poses[t + 1]) @ poses[t] @ np.linalg.inv(cam2_from_cam0)
    moved = points @ motion[:3, :3].T + motion[:3, 3]
    pix = moved @ K.T
    su, sv = pix[..., 0] / pix[..., 2], pix[..., 1] / pix[..., 2]
    x0, y0 = np.floor(su), np.floor(sv)
    inside = (x0 >= 0) & (x0 + 1 < width) & (y0 >= 0) & (y0 + 1 < height) & np.isfinite(depth)
    inside &= moved[..., 2] > 0.5
    x0, y0 = np.clip(x0, 0, width - 2).astype(int), np.clip(y0, 0, height - 2).astype(int)
    wx, wy = (su - x0)[..., None], (sv - y0)[..., None]
    top = source[y0, x0] * (1 - wx) + source[y0, x0 + 1] * wx
    bottom = source[y0 + 1, x0] * (1 - wx) + source[y0 + 1, x0 + 1] * wx
    warped = top * (1 - wy) + bottom * wy
    assert inside.mean() > 0.4
    # Each frame has its own exposure: compare at equal mean brightness.
    warped = warped * target[inside].mean() / warped[inside].mean()
    source = source * target[inside].mean() / source[inside].mean()
    assert _mean_abs(target, warped, inside) < 0.5 * _mean_abs(target, source, inside)


def test_render_frame_depth_of_flat_ground_follows_the_pixel_convention() -> None:
    """Over an empty plane, a level camera at height h sees depth fy·h / (r + 1 - cy) in row r (the
    written P_rect's 1-based centres), with and without supersampling."""
    empty = Boxes(
        center=np.zeros((0, 3)),
        rot=np.zeros((0, 3, 3)),
        half=np.zeros((0, 3)),
        kind=np.zeros(0, np.int64),
        color=np.zeros((0, 3), np.float32),
        param=np.zeros((0, 4), np.float32),
        key=np.zeros(0, np.uint32),
    )
    road = Road(amp=np.zeros(1), wavelength=np.ones(1), phase=np.zeros(1), half_width=4.0, sidewalk=2.0)
    world = World(road, empty, np.array([0.0, -1.0, 0.0]), np.full(3, 0.5), np.full(3, 0.8), key=1)
    rig = make_rig(48, 160)
    pose = np.eye(4)
    pose[1, 3] = -1.65
    rows = np.arange(48)
    expected = rig.fy * 1.65 / (rows + 1 - rig.cy)
    for ss in (1, 2):
        rgb, depth = render_frame(world, pose, rig, supersample=ss)
        assert rgb.shape == (48, 160, 3) and 0 <= rgb.min() and rgb.max() <= 1
        ground = expected > 0
        assert np.all(np.isinf(depth[~ground]) | (depth[~ground] > 200))  # sky or the far end of the ground
        near = ground & (expected < 100)  # the rows near the end of the ground mix it with the sky
        assert np.allclose(depth[near], np.broadcast_to(expected[near, None], depth[near].shape), rtol=1e-4)


def test_calibration_describes_the_rig(tiny_dataset: Path) -> None:
    rig = load_rig(tiny_dataset)
    height, width = json.loads((tiny_dataset / "manifest.json").read_text())["native_size"]
    for date_dir in sorted(p for p in (tiny_dataset / "raw").iterdir() if p.name != "splits"):
        cam = parse_calib(date_dir / "calib_cam_to_cam.txt")
        velo = parse_calib(date_dir / "calib_velo_to_cam.txt")
        assert isinstance(cam["calib_time"], str) and isinstance(velo["calib_time"], str)
        for c in range(4):
            for key, n in (("S", 2), ("K", 9), ("D", 5), ("R", 9), ("T", 3), ("S_rect", 2), ("R_rect", 9)):
                assert cam[f"{key}_{c:02d}"].shape == (n,)
        p2, p3 = cam["P_rect_02"].reshape(3, 4), cam["P_rect_03"].reshape(3, 4)
        b2, b3 = p2[0, 3] / -p2[0, 0], p3[0, 3] / -p3[0, 0]
        assert b2 == pytest.approx(-0.06, abs=1e-6) and b3 - b2 == pytest.approx(0.54, abs=1e-6)
        assert p2[0, 0] == pytest.approx(721.5377 * width / 1242, rel=1e-6) and p2[0, 0] == rig.fx
        assert abs(p2[0, 2] - width / 2) < 0.1 * width and abs(p2[1, 2] - height / 2) < 0.15 * height
        assert tuple(cam["S_rect_02"]) == (width, height)
        assert np.allclose(cam["R_rect_00"], np.eye(3).reshape(-1))
        rot = velo["R"].reshape(3, 3)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-5)
        assert np.allclose(rot, [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=0.03)
        # The LiDAR sits ~0.27 m behind and ~0.08 m above the cameras.
        assert velo["T"][2] == pytest.approx(-0.27, abs=0.01) and velo["T"][1] == pytest.approx(
            -0.076, abs=0.01
        )
    image = Image.open(next(drives(tiny_dataset)[0].glob("image_02/data/*.png")))
    assert image.size == (width, height)
    odo = parse_calib(tiny_dataset / "odometry" / "sequences" / "09" / "calib.txt")
    assert np.allclose(odo["P2"], cam["P_rect_02"], rtol=1e-6)
    assert np.allclose(odo["Tr"].reshape(3, 4)[:, :3].reshape(-1), velo["R"], atol=1e-6)


# --------------------------------------------------------------------------------------------------
# Layout and splits
# --------------------------------------------------------------------------------------------------


def test_layout_and_split_files(tiny_dataset: Path) -> None:
    raw = tiny_dataset / "raw"
    train, val, test = (split_lines(raw / "splits" / f"{s}_files.txt") for s in ("train", "val", "test"))
    assert train and val and test
    for folder, frame, side in train + val + test:
        assert side == "l"
        i = int(frame)
        drive = raw / folder
        for path in (
            drive / "image_02" / "data" / f"{i:010d}.png",
            drive / "image_03" / "data" / f"{i:010d}.png",
            drive / "velodyne_points" / "data" / f"{i:010d}.bin",
            drive / "proj_depth" / "groundtruth" / "image_02" / f"{i:010d}.png",
            drive.parent / "calib_cam_to_cam.txt",
            drive.parent / "calib_velo_to_cam.txt",
        ):
            assert path.is_file(), path
    for folder, frame, _ in train + val:
        for neighbour in (int(frame) - 1, int(frame) + 1):
            assert (raw / folder / "image_02" / "data" / f"{neighbour:010d}.png").is_file()
    assert all(len(frame) == 10 for _, frame, _ in test)  # zero padded like the real Eigen list
    assert {f for f, _, _ in test}.isdisjoint({f for f, _, _ in train + val})
    assert set(map(tuple, train)).isdisjoint(map(tuple, val))

    stereo = tiny_dataset / "kitti_stereo"
    pairs = split_lines(stereo / "test_files.txt")
    assert (
        len(pairs) == json.loads((tiny_dataset / "manifest.json").read_text())["counts"]["kitti_stereo_pairs"]
    )
    for left, right in pairs:
        assert (stereo / left).is_file() and (stereo / right).is_file()
        name = Path(left).name
        for sub in ("disp_noc_0", "disp_occ_0"):
            assert read_png(stereo / "training" / sub / name).dtype in (np.uint16, np.int32)
        assert (stereo / "training" / "calib_cam_to_cam" / name.replace("_10.png", ".txt")).is_file()

    odometry = tiny_dataset / "odometry"
    lines = split_lines(odometry / "test_files_09.txt")
    seq = odometry / "sequences" / "09"
    times = np.loadtxt(seq / "times.txt")
    poses = np.loadtxt(odometry / "poses" / "09.txt")
    assert len(times) == len(poses) == len(list((seq / "image_2").glob("*.png")))
    # monodepth2's odometry lists name the pairs (i, i+1): one line fewer than frames (1590 for 1591).
    assert [int(frame) for _, frame, _ in lines] == list(range(len(poses) - 1))
    assert np.allclose(np.diff(times), 0.1, atol=0.005)
    assert np.allclose(poses[0], np.eye(4)[:3].reshape(-1))
    steps = np.linalg.norm(np.diff(poses[:, [3, 7, 11]], axis=0), axis=1)
    assert np.all((steps > 0.3) & (steps < 2.0))  # ~1 m per frame at 10 Hz
    assert poses[-1, 11] > 0.8 * steps.sum()  # driving forward along camera z
    for seq_id, frame, side in lines:
        assert (seq_id, side) == ("9", "l")
        assert (seq / "image_3" / f"{int(frame):06d}.png").is_file()

    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert manifest["complete"] and manifest["preset"] == "tiny" and manifest["seed"] == 0
    assert manifest["rig"]["baseline"] == pytest.approx(0.54)
    assert manifest["counts"]["raw_test"] == len(test)


def test_dense_depth_has_no_sky_and_images_have_texture(tiny_dataset: Path) -> None:
    drive = drives(tiny_dataset)[0]
    name = sorted((drive / "image_02" / "data").glob("*.png"))[1].name
    depth = read_uint16(drive / "proj_depth" / "groundtruth" / "image_02" / name)
    image = read_rgb(drive / "image_02" / "data" / name)
    sky = depth == 0
    assert 0.02 < sky.mean() < 0.6 and not sky[-1].any()  # sky at the top, ground at the bottom
    assert depth.max() < 256
    # Texture everywhere there is a surface: strong horizontal gradients, not flat colour.
    grad = np.abs(np.diff(image.mean(-1), axis=1))
    assert grad[~sky[:, 1:]].mean() > 0.01


# --------------------------------------------------------------------------------------------------
# Determinism, caching, atomicity, CLI
# --------------------------------------------------------------------------------------------------


def _digest(root: Path) -> dict[str, str]:
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if path.name == "manifest.json":
            manifest = json.loads(data)
            manifest.pop("generation_seconds")
            data = json.dumps(manifest, sort_keys=True).encode()
        out[str(path.relative_to(root))] = hashlib.sha256(data).hexdigest()
    return out


def test_cli_output_is_deterministic_across_processes(
    tiny_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Same seed with a 2-process pool gives byte-identical files; the CLI prints time and size."""
    out = tmp_path / "again"
    assert synth_main(["--out", str(out), "--preset", "tiny", "--seed", "0", "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "generated preset 'tiny' seed 0 in" in printed and " s" in printed
    for fmt in ("raw", "kitti_stereo", "odometry", "total"):
        assert fmt in printed and "MB" in printed and "files" in printed
    assert _digest(out) == _digest(tiny_dataset)
    assert synth_main(["--out", str(out), "--preset", "tiny", "--seed", "0"]) == 0
    assert "already present, not regenerated" in capsys.readouterr().out
    assert synth_main(["--out", str(out), "--preset", "tiny", "--seed", "1"]) == 1
    assert "seed 0" in capsys.readouterr().err


def test_different_seed_gives_a_different_world() -> None:
    rig = make_rig(32, 96)
    frames = []
    for seed in (0, 1):
        world, poses = sequence_world(seed, "raw", 0, 2)
        frames.append(render_frame(world, poses[0], rig)[0])
    assert np.abs(frames[0] - frames[1]).mean() > 0.02


def test_second_generate_is_cached_and_does_not_touch_files(tiny_dataset: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in tiny_dataset.rglob("*")}
    started = time.perf_counter()
    assert generate(tiny_dataset, preset="tiny", seed=0) == tiny_dataset
    assert time.perf_counter() - started < 0.5
    assert {p: p.stat().st_mtime_ns for p in tiny_dataset.rglob("*")} == before


def test_existing_root_of_another_preset_or_seed_raises(tiny_dataset: Path) -> None:
    with pytest.raises(DataError, match="preset 'tiny' seed 0"):
        generate(tiny_dataset, preset="default", seed=0)
    with pytest.raises(DataError, match=r"manifest\.json"):
        generate(tiny_dataset, preset="tiny", seed=5)


def test_foreign_non_empty_root_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match=r"no manifest\.json"):
        generate(tmp_path, preset="tiny")
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_failed_generation_leaves_no_partial_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def failing_job(job: object, seed: int, preset: str) -> None:
        calls.append(job)
        if len(calls) == 2:
            raise RuntimeError("disk full")

    monkeypatch.setattr(writer, "_run_job", failing_job)
    with pytest.raises(RuntimeError, match="disk full"):
        generate(tmp_path / "world", preset="tiny", workers=1)
    assert list(tmp_path.iterdir()) == []  # neither the root nor the temporary folder


def test_unknown_preset_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown preset"):
        generate(tmp_path / "x", preset="huge")


def test_presets_are_sized_as_documented() -> None:
    presets = PRESETS
    assert sum(presets["bench_eigen"].test_drives) == 697
    default = presets["default"]
    interior = sum(n - 2 for n in default.train_drives)
    assert len(default.train_drives) >= 4 and interior >= 280 and default.workers <= 2
