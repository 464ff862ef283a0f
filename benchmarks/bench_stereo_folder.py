"""A trained stereo-folder model against OpenCV's semi-global block matcher on the same real pairs.

Every pair of a stereo folder with ground truth (``disp/``) is scored as ``eval.py eval=stereo_folder``
scores it (:class:`undemon.eval.stereo.DisparityMetrics` at the native size: EPE, bad-1/2/3 px, D1):

* **ours**: ``eval.py ckpt_path=CKPT eval=stereo_folder`` (DispNet seeding the semi-global matching of
  each pair, :mod:`undemon.semiglobal`) and, for reference, ``eval.semiglobal.enabled=false`` (DispNet's
  disparity alone), both as subprocesses of the product's ``eval.py``;
* **OpenCV**: ``cv2.StereoSGBM`` in its 3-way mode with the parameters below, its invalid pixels filled
  once as the issue states (from the left neighbour in the row, 0 where there is none) and once as our
  matching fills them (the farther of the nearest valid neighbours left and right).

OpenCV is a benchmark-only dependency (``pip install 'undemon[bench]'``)::

    python benchmarks/bench_stereo_folder.py --folder DIR --ckpt RUN/checkpoints/last.ckpt [--json out.json]

Without ``--folder`` the Middlebury 2006 Aloe pair that Debian's ``opencv-doc`` ships is laid out as a
stereo folder in a temporary directory.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

REPO_ROOT = Path(__file__).resolve().parents[1]
#: Where Debian's opencv-doc puts Middlebury's Aloe pair and its ground truth.
ALOE = Path("/usr/share/doc/opencv-doc/examples/data")
#: OpenCV's parameters (3-way SGBM on the colour images): range, block, and its usual P1/P2 rule.
SGBM = {"num_disparities": 208, "block_size": 5, "p1_factor": 8, "p2_factor": 32}


def aloe_folder(root: Path) -> Path:
    """Aloe as a stereo folder (left/, right/, disp/, calib.yaml; Aloe has no calibration: nominal)."""
    for side, name in (("left", "aloeL.jpg"), ("right", "aloeR.jpg")):
        (root / side).mkdir(parents=True)
        shutil.copy(ALOE / name, root / side / "aloe.jpg")
    (root / "disp").mkdir()
    shutil.copy(ALOE / "aloeGT.png", root / "disp" / "aloe.png")
    (root / "calib.yaml").write_text("focal: 3740.0\nbaseline: 0.16\n")
    return root


def sgbm_rows(folder: Path) -> list[dict[str, Any]]:
    """OpenCV SGBM's scores with both hole fillings, averaged over the folder's pairs with ground truth."""
    import cv2
    import numpy as np
    import torch

    from undemon.data.stereo_folder import StereoFolderDataset
    from undemon.eval.stereo import DisparityMetrics
    from undemon.semiglobal import background_fill

    dataset = StereoFolderDataset(folder, 32, 32, with_gt=True)
    block = SGBM["block_size"]
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=SGBM["num_disparities"],
        blockSize=block,
        P1=SGBM["p1_factor"] * 3 * block * block,
        P2=SGBM["p2_factor"] * 3 * block * block,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    fills = {"left neighbour (issue #22)": _left_fill, "background neighbour (as ours)": None}
    metrics = {name: DisparityMetrics() for name in fills}
    seconds = 0.0
    for index, name in enumerate(dataset.names):
        left = cv2.imread(str(folder / "left" / name))
        right = cv2.imread(str(folder / "right" / name))
        started = time.perf_counter()
        disp = matcher.compute(left, right).astype(np.float32) / 16.0
        seconds += time.perf_counter() - started
        gt = dataset[index]["gt_disp"]
        width = disp.shape[1]
        invalid = torch.from_numpy(disp < 0)
        raw = torch.from_numpy(disp)
        for fill, metric in metrics.items():
            if fills[fill] is None:
                filled = background_fill(raw, ~invalid, torch.zeros_like(raw))
            else:
                filled = fills[fill](raw, invalid)
            metric.update([filled / width], [gt])
    params = (
        f"3-way, {SGBM['num_disparities']} disparities, block {block}, "
        f"P1/P2 = {SGBM['p1_factor']}/{SGBM['p2_factor']}·3·{block}²"
    )
    return [
        {"method": f"OpenCV SGBM, holes from the {fill}", "params": params, "seconds": seconds, **_numbers(m)}
        for fill, m in metrics.items()
    ]


def _left_fill(disp: Any, invalid: Any) -> Any:
    """Invalid pixels take the nearest valid value to their left in the row, 0 where there is none."""
    import torch

    w = disp.shape[1]
    columns = torch.arange(w).expand_as(disp)
    index = torch.cummax(torch.where(invalid, -1, columns), dim=1).values
    return torch.where(index >= 0, disp.gather(1, index.clamp_min(0)), 0.0)


def _numbers(metric: Any) -> dict[str, float]:
    return {k: float(v) for k, v in metric.compute().items()}


def ours(folder: Path, ckpt: Path, semiglobal: bool, out: Path) -> dict[str, Any]:
    """``eval.py ckpt_path=CKPT eval=stereo_folder`` on ``folder`` (a subprocess, as a user runs it)."""
    cmd = [
        sys.executable,
        str(REPO_ROOT / "eval.py"),
        f"ckpt_path={ckpt}",
        "eval=stereo_folder",
        # The checkpoint knows its data (stereo_folder); only the folder is given.
        f"data.root={folder}",
        f"eval.semiglobal.enabled={str(semiglobal).lower()}",
        f"hydra.run.dir={out}",
    ]
    started = time.perf_counter()
    done = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"eval.py failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    report = json.loads((out / "eval_metrics.json").read_text())
    label = "DispNet + semi-global matching (eval=stereo_folder)" if semiglobal else "DispNet alone"
    params = "eval.semiglobal.* defaults" if semiglobal else "eval.semiglobal.enabled=false"
    return {
        "method": f"ours: {label}",
        "params": params,
        "seconds": time.perf_counter() - started,
        "timing_s": report.get("timing_s", {}),
        **report["metrics"],
    }


def tables(result: dict[str, Any]) -> list[bc.Table]:
    columns = ["epe", "bad1", "bad2", "bad3", "d1_all"]
    rows = [[r["method"], r["params"], *(r[c] for c in columns), r["seconds"]] for r in result["rows"]]
    header = ["method", "parameters", "EPE px", "bad-1 %", "bad-2 %", "bad-3 %", "D1 %", "seconds"]
    return [bc.Table(f"Stereo folder {result['folder']} ({result['pairs']} pair(s))", header, rows)]


def main() -> None:
    parser = bc.base_parser(__doc__.splitlines()[0])
    parser.add_argument(
        "--folder", type=Path, default=None, help="a stereo folder with disp/ (default: Aloe)"
    )
    parser.add_argument("--ckpt", type=Path, default=None, help="a checkpoint of train.py data=stereo_folder")
    args = parser.parse_args()
    usage = bc.Usage()
    with tempfile.TemporaryDirectory(prefix="undemon-stereo-") as tmp:
        folder = args.folder if args.folder is not None else aloe_folder(Path(tmp) / "aloe")
        rows = []
        if args.ckpt is not None:
            rows += [ours(folder, args.ckpt, sg, Path(tmp) / f"eval_{sg}") for sg in (True, False)]
        rows += sgbm_rows(folder)
        from undemon.data.stereo_folder import StereoFolderDataset

        pairs = len(StereoFolderDataset(folder, 32, 32, with_gt=True))
        result = {"folder": str(args.folder or "Aloe (opencv-doc)"), "pairs": pairs, "rows": rows}
        bc.finish(sys.modules[__name__], result, usage, args.json)


if __name__ == "__main__":
    main()
