"""Run every benchmark topic, print the tables and the issue's targets, write ``benchmarks/results.json``.

    python benchmarks/run_all.py                 # everything (~15-20 min on an idle 2-core CPU)
    python benchmarks/run_all.py --only nets,eval
    python benchmarks/run_all.py --quick         # smoke run: tiny sizes, prints only (or --out FILE)
    nox -s bench [-- --only train]

Topics: ``nets`` (FLOPs, params, matmul peak, DispNet inference variants), ``train`` (full step vs bare
nets, loss prototypes), ``loader`` (DataLoader throughput vs the step rate), ``eval`` (Eigen GT
generation + metrics). ``--only`` merges the new sections into the existing results file, so topics can
be re-measured one at a time; the headline keys are recomputed from whatever sections the file holds.

Headline keys (the issue's four figures, with its targets on 2 CPU cores):

=========================  ==============================================================  ========
key                        meaning                                                         target
=========================  ==============================================================  ========
dispnet_matmul_fraction    best DispNet inference FLOP/s at 256x512 / fp32 matmul FLOP/s   >= 0.70
step_overhead_d_dis_p      full d_dis_p training step / bare nets forward+backward         <= 1.25
loader_over_step_rate      loader samples/s (default workers, + augmentation) / step's     >= 2.0
eigen_eval_seconds         GT generation + evaluation of the 697 Eigen frames              <= 20 s
=========================  ==============================================================  ========
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc
import bench_eval
import bench_loader
import bench_nets
import bench_train

TOPICS = ("nets", "train", "loader", "eval")
#: (key, target, direction): the figure must be >= target ("min") or <= target ("max").
TARGETS: tuple[tuple[str, float, str], ...] = (
    ("dispnet_matmul_fraction", 0.70, "min"),
    ("step_overhead_d_dis_p", 1.25, "max"),
    ("loader_over_step_rate", 2.0, "min"),
    ("eigen_eval_seconds", 20.0, "max"),
)


def headline(results: dict[str, Any]) -> dict[str, Any]:
    """The four issue figures (and their companions) from the topic sections present in ``results``."""
    out: dict[str, Any] = {}
    nets = results.get("nets", {})
    out["dispnet_matmul_fraction"] = nets.get("dispnet_matmul_fraction")
    out["dispnet_matmul_fraction_config"] = nets.get("dispnet_matmul_fraction_config")
    out["dispnet_fp32_matmul_fraction"] = nets.get("dispnet_fp32_matmul_fraction")
    train = results.get("train", {})
    out["step_overhead_d_dis_p"] = train.get("step_overhead_d_dis_p")
    out["step_overhead_d_dis_p_case"] = train.get("headline_case")
    paper = train.get("cases", {}).get("d_dis_p@256x512b4", {})
    out["step_overhead_d_dis_p_256x512"] = paper.get("overhead")
    loader = results.get("loader", {})
    if loader and train:
        bench_loader.add_step_ratios(loader, bench_loader.step_rates_from(train))
    cases = loader.get("cases", {})
    key = loader.get("headline_case", "64x128b8")
    out["loader_over_step_rate"] = cases.get(key, {}).get("loader_over_step_rate")
    out["loader_over_step_rate_case"] = key
    out["loader_over_step_rate_cached_decode"] = cases.get(key + "+cached_decode", {}).get(
        "epoch2_over_step_rate"
    )
    out["loader_over_step_rate_256x512"] = cases.get("256x512b4", {}).get("loader_over_step_rate")
    ev = results.get("eval", {})
    out["eigen_eval_seconds"] = ev.get("eigen_eval_seconds")
    out["eigen_eval_seconds_kitti_scale"] = (
        ev.get("case", {}).get("kitti_scale", {}).get("eigen_eval_seconds_697")
    )
    out["targets"] = {
        key: {
            "value": out.get(key),
            "target": f"{'>=' if direction == 'min' else '<='} {target}",
            "met": None
            if out.get(key) is None
            else (out[key] >= target if direction == "min" else out[key] <= target),
        }
        for key, target, direction in TARGETS
    }
    return out


def print_summary(results: dict[str, Any]) -> None:
    rows = [
        [key, t["value"], t["target"], {True: "yes", False: "NO", None: "-"}[t["met"]]]
        for key, t in results["targets"].items()
    ]
    machine = results.get("machine", {})
    bc.print_table(
        f"Issue #8 targets — {machine.get('cpu')}, {machine.get('cores')} cores, "
        f"torch {machine.get('torch')}, "
        f"load average {machine.get('load_average')} (start) / {machine.get('load_average_end')} (end)",
        ["figure", "value", "target", "met"],
        rows,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one repetition (smoke run)")
    parser.add_argument(
        "--only", default=",".join(TOPICS), help=f"comma-separated subset of {','.join(TOPICS)}"
    )
    parser.add_argument("--repeats", type=int, default=None, help="override every topic's repetitions")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"results file (default {bc.DEFAULT_RESULTS.relative_to(bc.REPO_ROOT)}; --quick writes none)",
    )
    args = parser.parse_args()
    topics = [t.strip() for t in args.only.split(",") if t.strip()]
    unknown = sorted(set(topics) - set(TOPICS))
    if unknown:
        parser.error(f"unknown topic(s) {unknown}; choose from {','.join(TOPICS)}")
    out_path = args.out if args.out is not None else (None if args.quick else bc.DEFAULT_RESULTS)

    # Merge into the existing file so that `--only X` refreshes one topic and keeps the others.
    results: dict[str, Any] = bc.read_json(out_path) if out_path is not None else {}
    machine = bc.machine_info()
    results["machine"] = machine
    results.setdefault("commands", {})
    modules = {"nets": bench_nets, "train": bench_train, "loader": bench_loader, "eval": bench_eval}
    for topic in TOPICS:
        if topic not in topics:
            continue
        started = time.perf_counter()
        print(f"== {topic} ==", flush=True)
        section = modules[topic].run(quick=args.quick, repeats=args.repeats)
        section["seconds"] = time.perf_counter() - started
        section["load_average_after"] = bc.load_average()
        section["measured_at_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        results[topic] = section
        results["commands"][topic] = bc.command_line()
        if topic == "loader" and "train" in results:
            bench_loader.add_step_ratios(section, bench_loader.step_rates_from(results["train"]))
        modules[topic].print_tables(section)
        if out_path is not None:  # write after every topic: a crash later keeps what was measured
            results.update(headline(results))
            bc.write_json_atomic(out_path, results)
    machine["load_average_end"] = bc.load_average()
    results.update(headline(results))
    print_summary(results)
    if out_path is not None:
        bc.write_json_atomic(out_path, results)
        print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
