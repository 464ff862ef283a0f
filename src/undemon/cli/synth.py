"""``undemon-synth``: generate (or find already generated) the synthetic KITTI-format world."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from undemon.errors import UndemonError
from undemon.synth.planner import PRESETS
from undemon.synth.writer import generate, read_manifest


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="undemon-synth",
        description="Render the synthetic driving world in the KITTI raw / stereo 2015 / odometry formats.",
    )
    parser.add_argument("--out", required=True, help="dataset root to create (left untouched if complete)")
    parser.add_argument("--preset", default="default", choices=sorted(PRESETS), help="size preset")
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help="render processes (default: preset's)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status (0 ok, 1 bad input/existing other dataset)."""
    args = _parser().parse_args(argv)
    started = time.perf_counter()
    try:
        cached = _manifest_or_none(args.out) is not None
        root = generate(args.out, preset=args.preset, seed=args.seed, workers=args.workers)
        manifest = read_manifest(root)
    except UndemonError as exc:
        print(f"undemon-synth: error: {exc}", file=sys.stderr)
        return 1
    if cached:
        print(
            f"{root}: preset '{args.preset}' seed {args.seed} already present, not regenerated "
            f"(generated in {manifest['generation_seconds']:.1f} s)"
        )
    else:
        print(
            f"{root}: generated preset '{args.preset}' seed {args.seed} in "
            f"{time.perf_counter() - started:.1f} s"
        )
    total_files = total_bytes = 0
    for fmt, size in manifest["size"].items():
        total_files += size["files"]
        total_bytes += size["bytes"]
        print(f"  {fmt:<12} {size['bytes'] / 1e6:8.1f} MB  {size['files']:6d} files")
    print(f"  {'total':<12} {total_bytes / 1e6:8.1f} MB  {total_files:6d} files")
    return 0


def _manifest_or_none(root: str) -> dict | None:
    """The manifest under ``root`` if there is a readable complete one, else None."""
    try:
        return read_manifest(root)
    except UndemonError:
        return None


if __name__ == "__main__":
    sys.exit(main())
