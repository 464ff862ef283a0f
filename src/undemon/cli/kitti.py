"""``undemon-kitti``: preparing real KITTI, and a KITTI-shaped synthetic stand-in for it.

    undemon-kitti check --root DIR                     # the Eigen recipe's lists (train, val, test)
    undemon-kitti check --root DIR --test pkg://eigen/test_files.txt
    undemon-kitti archives [--split LIST ...]          # the raw archives the lists need
    undemon-kitti world --out DIR --split pkg://eigen/test_files.txt [--drives 2 --frames-per-drive 3]

``check`` prints, per list and per drive, how many of the files the list references exist (left/right
images of every line and of the neighbours ``--num-frames`` reads, Velodyne scans of the evaluated
lists, calibration per date) and names the missing ones; it exits 1 when anything is missing.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from undemon.errors import UndemonError
from undemon.kitti.check import OTHER_ARCHIVES, SplitReport, check_split, raw_archives
from undemon.kitti.splits import PKG_PREFIX, parse_split_file, resolve_split_path, shipped_splits

#: What ``data=kitti_eigen`` reads (``conf/data/kitti_eigen.yaml``), checked when no list is given.
EIGEN_LISTS = {
    "train": f"{PKG_PREFIX}eigen_full/train_files.txt",
    "val": f"{PKG_PREFIX}eigen_full/val_files.txt",
    "test": f"{PKG_PREFIX}eigen/test_files.txt",
}
#: ``experiment=paper_kitti``'s ``data.num_frames`` (t, t+1: the paper's one temporal source).
PAPER_NUM_FRAMES = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="undemon-kitti", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    check = sub.add_parser("check", help="count the files a split references, name the missing ones")
    check.add_argument("--root", required=True, help="the tree the lists are relative to (raw root etc.)")
    for stage, what in (
        ("train", "images + neighbours"),
        ("val", "images + neighbours + ground truth"),
        ("test", "images + ground truth"),
    ):
        check.add_argument(
            f"--{stage}", action="append", default=[], metavar="LIST", help=f"a {stage} list ({what})"
        )
    check.add_argument(
        "--num-frames",
        type=int,
        default=PAPER_NUM_FRAMES,
        help=f"snippet length of train/val (data.num_frames; default {PAPER_NUM_FRAMES}, paper_kitti's)",
    )
    check.add_argument("--test-num-frames", type=int, default=1, help="snippet length of test (default 1)")
    check.add_argument("--image-ext", default="auto", choices=("auto", "png", "jpg"), help="data.image_ext")
    check.add_argument(
        "--max-listed", type=int, default=20, help="missing files named per drive (0: all; default 20)"
    )

    archives = sub.add_parser("archives", help="the KITTI raw archives the lists need")
    archives.add_argument(
        "--split", action="append", default=[], metavar="LIST", help="default: every shipped list"
    )

    world = sub.add_parser("world", help="write a KITTI-shaped synthetic tree for some lists")
    world.add_argument("--out", required=True, help="the world's root (left untouched if complete)")
    world.add_argument("--split", action="append", required=True, metavar="LIST", help="a list to cover")
    world.add_argument("--drives", type=int, default=None, help="first N drives of each list (default all)")
    world.add_argument("--frames-per-drive", type=int, default=None, help="frames kept per drive")
    world.add_argument("--no-neighbours", action="store_true", help="do not render t-1 / t+1")
    world.add_argument("--image-ext", default="png", choices=("png", "jpg"))
    world.add_argument("--render-scale", type=float, default=1.0, help="render at this fraction, resize")
    world.add_argument("--seed", type=int, default=0)
    world.add_argument("--workers", type=int, default=1, help="render processes")
    return parser


# --------------------------------------------------------------------------------------------------
# check
# --------------------------------------------------------------------------------------------------


def print_report(report: SplitReport, stage: str, max_listed: int) -> None:
    """The per-drive table of one list and its missing files."""
    what = "images, neighbours" if report.num_frames > 1 else "images"
    if report.evaluated:
        what += ", ground truth"
    print(
        f"{stage} {report.split}: {report.lines} lines, {len(report.drives)} drives, "
        f"num_frames {report.num_frames} ({what})"
    )
    width = max(len(d.folder) for d in report.drives)
    print(f"  {'drive'.ljust(width)}  lines   present / referenced  drive ends")
    for drive in report.drives:
        state = "  image folder missing" if drive.folder_missing else ""
        print(
            f"  {drive.folder.ljust(width)}  {drive.lines:5d}  {drive.present:9d} / {drive.referenced:<10d}"
            f"  {drive.boundary:10d}{state}"
        )
    calib_ok = sum(report.calibration.values())
    print(f"  calibration and poses: {calib_ok} / {len(report.calibration)} present")
    for path, ok in report.calibration.items():
        if not ok:
            print(f"    missing: {path}")
    for drive in report.drives:
        if not drive.missing:
            continue
        if drive.folder_missing:
            print(f"    missing: {drive.folder} (the whole drive: {len(drive.missing)} files)")
            continue
        shown = drive.missing if max_listed <= 0 else drive.missing[:max_listed]
        for path in shown:
            print(f"    missing: {path}")
        if len(shown) < len(drive.missing):
            print(f"    ... and {len(drive.missing) - len(shown)} more in {drive.folder} (--max-listed 0)")


def _check(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    root = Path(args.root)
    if not root.is_dir():
        print(f"undemon-kitti: error: {root}: not a directory", file=sys.stderr)
        return 2
    lists = {"train": args.train, "val": args.val, "test": args.test}
    if not any(lists.values()):
        lists = {stage: [value] for stage, value in EIGEN_LISTS.items()}
    total_referenced = total_missing = 0
    for stage, values in lists.items():
        for value in values:
            entries = parse_split_file(resolve_split_path(value, root))
            num_frames = args.test_num_frames if stage == "test" else args.num_frames
            report = check_split(
                root, entries, value, num_frames, evaluated=stage != "train", image_ext=args.image_ext
            )
            print_report(report, stage, args.max_listed)
            total_referenced += report.referenced
            total_missing += report.missing_count
    seconds = time.perf_counter() - started
    verdict = "complete" if total_missing == 0 else "INCOMPLETE"
    print(
        f"{root}: {verdict}: {total_missing} of {total_referenced} referenced files missing "
        f"(checked in {seconds:.1f} s)"
    )
    return 0 if total_missing == 0 else 1


# --------------------------------------------------------------------------------------------------
# archives
# --------------------------------------------------------------------------------------------------


def archives_text(splits: Sequence[str] | None = None) -> str:
    """The archive list of ``splits`` (default: every shipped list), one block per list; the shipped
    ``docs/kitti_archives.txt`` is this text for the shipped lists."""
    names = list(splits) if splits else [f"{PKG_PREFIX}{name}" for name in shipped_splits()]
    lines = [
        "# KITTI archives each split list needs (written by `undemon-kitti archives`).",
        "# Raw drives and calibration: the KITTI raw data page, one <drive>_sync.zip per drive and one",
        "# <date>_calib.zip per date; unzip every archive in the raw root (each holds <date>/...).",
    ]
    for value in names:
        entries = parse_split_file(resolve_split_path(value, "."))
        kinds = {e.kind for e in entries}
        lines.append("")
        drives = len({e.folder for e in entries})
        lines.append(f"[{value}]  {len(entries)} lines, {drives} drives/sequences")
        archives = raw_archives(entries)
        for kind in sorted(kinds - {"raw"}):
            archives += list(OTHER_ARCHIVES[kind])
        lines += archives
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------
# world
# --------------------------------------------------------------------------------------------------


def _world(args: argparse.Namespace) -> int:
    from undemon.synth.planner import KittiWorldSpec
    from undemon.synth.writer import generate_kitti

    spec = KittiWorldSpec(
        splits=tuple(args.split),
        drives=args.drives,
        frames_per_drive=args.frames_per_drive,
        neighbours=not args.no_neighbours,
        image_ext=args.image_ext,
        render_scale=args.render_scale,
        seed=args.seed,
    )
    try:
        manifest = generate_kitti(args.out, spec, workers=args.workers)
    except ValueError as err:
        print(f"undemon-kitti: error: {err}", file=sys.stderr)
        return 2
    print(
        f"{args.out}: {manifest['counts']['stereo_frames_rendered']} stereo frames in "
        f"{manifest['generation_seconds']:.1f} s ({manifest['seconds_per_frame']:.2f} s and "
        f"{manifest['cpu_seconds_per_frame']:.2f} CPU-s per frame, render processes: {manifest['workers']})"
    )
    for info in manifest["splits"].values():
        print(f"  {info['tree']}/{info['path']}: {info['lines']} of {info['of']} lines")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 1 files missing, 2 bad arguments or data)."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "check":
            return _check(args)
        if args.command == "archives":
            sys.stdout.write(archives_text(args.split))
            return 0
        return _world(args)
    except UndemonError as err:
        print(f"undemon-kitti: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
