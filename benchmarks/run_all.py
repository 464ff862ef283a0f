"""Run every benchmark topic, print the tables and the targets, write ``benchmarks/results.json``.

    python benchmarks/run_all.py                 # every topic (≤ 15 min on a quiet 2-core CPU)
    python benchmarks/run_all.py --only nets,eval
    python benchmarks/run_all.py --quick         # smoke run (≤ 2 min): tiny sizes, prints only (or --out)
    python benchmarks/run_all.py --markdown      # the README tables of results.json
    nox -s bench [-- --only train]

Topics (:data:`TOPICS`, one ``bench_<topic>.py`` each): ``nets`` (FLOPs, params, DispNet inference
backends against each dtype's matmul peak), ``train`` (full step vs bare nets, loss functions),
``loader`` (DataLoader throughput vs the step rate), ``eval`` (LiDAR GT against the plain recipe, Eigen
GT + metrics), ``kitti`` (decode and loader workers at KITTI's 375x1242, the KITTI-shaped world,
eval.py over all 697 Eigen lines). ``--only`` merges the new sections into the existing results file,
so topics can be re-measured one at a time; the headline keys are recomputed from whatever sections the
file holds. ``bench_seconds`` is the wall time of a run of every topic (data generation included).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc

#: Topic -> its module in this folder (each has ``run(quick, repeats, ...)`` and ``tables(section)``).
TOPICS: dict[str, str] = {
    "nets": "bench_nets",
    "train": "bench_train",
    "loader": "bench_loader",
    "eval": "bench_eval",
    "kitti": "bench_kitti",
}
#: Seconds a run of every topic may take (``--quick``: the second figure).
BENCH_BUDGET_S, QUICK_BUDGET_S = 900.0, 120.0
#: (key, target, direction, issue): the figure must be >= target ("min") or <= target ("max").
TARGETS: tuple[tuple[str, float, str, str], ...] = (
    ("gt_speedup_vs_reference", 5.0, "min", "#18"),
    ("dispnet_fp32_fraction", 0.75, "min", "#23"),
    ("dispnet_bf16_fraction", 0.6, "min", "#23"),
    ("step_overhead_d_dis_p_eager", 1.2, "max", "#23"),
    ("step_overhead_d_dis_p_eager_256x512", 1.2, "max", "#23"),
    ("step_overhead_stereo_folder", 1.2, "max", "#23"),
    ("bench_seconds", BENCH_BUDGET_S, "max", "#23"),
    ("loader_over_step_rate", 2.0, "min", "#8"),
    ("eigen_eval_seconds", 20.0, "max", "#8"),
)
#: Where each headline key comes from: (topic, key in its section).
HEADLINE_SOURCES: dict[str, tuple[str, str]] = {
    "gt_speedup_vs_reference": ("eval", "gt_speedup_vs_reference"),
    "gt_cache_speedup_vs_reference": ("eval", "gt_cache_speedup_vs_reference"),
    "eigen_eval_seconds": ("eval", "eigen_eval_seconds"),
    "dispnet_fp32_fraction": ("nets", "dispnet_fp32_fraction"),
    "dispnet_fp32_fraction_config": ("nets", "dispnet_fp32_fraction_config"),
    "dispnet_bf16_fraction": ("nets", "dispnet_bf16_fraction"),
    "dispnet_bf16_fraction_config": ("nets", "dispnet_bf16_fraction_config"),
    "dispnet_fp32_fraction_best": ("nets", "dispnet_fp32_fraction_best"),
    "dispnet_fp32_fraction_best_config": ("nets", "dispnet_fp32_fraction_best_config"),
    "dispnet_bf16_fraction_best": ("nets", "dispnet_bf16_fraction_best"),
    "dispnet_bf16_fraction_best_config": ("nets", "dispnet_bf16_fraction_best_config"),
    "inference_default_backend": ("nets", "default_backend"),
    "step_overhead_d_dis_p_eager": ("train", "step_overhead_d_dis_p_eager"),
    "step_overhead_d_dis_p_eager_256x512": ("train", "step_overhead_d_dis_p_eager_256x512"),
    "step_overhead_stereo_folder": ("train", "step_overhead_stereo_folder"),
    "step_overhead_stereo_folder_precision": ("train", "step_overhead_stereo_folder_precision"),
}


def module(topic: str) -> Any:
    return importlib.import_module(TOPICS[topic])


def headline(results: dict[str, Any]) -> dict[str, Any]:
    """The issue figures (and their companions) from the topic sections present in ``results``."""
    out: dict[str, Any] = {
        key: results.get(topic, {}).get(name) for key, (topic, name) in HEADLINE_SOURCES.items()
    }
    loader, train = results.get("loader", {}), results.get("train", {})
    if loader and train:
        bench_loader = module("loader")
        bench_loader.add_step_ratios(loader, bench_loader.step_rates_from(train))
    cases = loader.get("cases", {})
    key = loader.get("headline_case", "64x128b8")
    out["loader_over_step_rate"] = cases.get(key, {}).get("loader_over_step_rate")
    out["loader_over_step_rate_256x512"] = cases.get("256x512b4", {}).get("loader_over_step_rate")
    out["bench_seconds"] = results.get("bench_seconds")
    budget = QUICK_BUDGET_S if results.get("quick") else BENCH_BUDGET_S
    out["targets"] = {}
    for key, target, direction, issue in TARGETS:
        target = budget if key == "bench_seconds" else target
        value = out.get(key)
        met = None if value is None else (value >= target if direction == "min" else value <= target)
        out["targets"][key] = {
            "value": value,
            "target": f"{'>=' if direction == 'min' else '<='} {target:g}",
            "met": met,
            "issue": issue,
        }
    return out


def targets_table(results: dict[str, Any]) -> bc.Table:
    machine = results.get("machine", {})
    rows = [
        [key, t["value"], t["target"], {True: "yes", False: "NO", None: "-"}[t["met"]], t["issue"]]
        for key, t in results["targets"].items()
    ]
    return bc.Table(
        f"Targets — {machine.get('cpu')}, {machine.get('cores')} cores, torch {machine.get('torch')}, "
        f"load average {machine.get('load_average')} (start)",
        ["figure", "value", "target", "met", "issue"],
        rows,
    )


def markdown(results: dict[str, Any]) -> str:
    """The README's results section from a results file: targets, then each topic's command and tables."""
    lines = [targets_table(results).markdown()]
    detail = results.get("time_to_quality_detail")
    if detail:
        seeds = ", ".join(str(run.get("seed")) for run in detail.get("runs", []))
        lines.append(
            f"`time_to_quality`: {bc.format_significant(results.get('time_to_quality'))} training CPU-s "
            f"(seeds {seeds}; {detail.get('definition')}; runs of {detail.get('commit')}; "
            f"`{detail.get('command')}`)\n"
        )
    for topic, section in ((t, results[t]) for t in TOPICS if t in results):
        usage = section.get("usage", {})
        lines.append(
            f"`{results.get('commands', {}).get(topic)}` — {section.get('measured_at_utc')}, "
            f"load {usage.get('load_average_start')} → {usage.get('load_average_end')}, "
            f"steal {usage.get('steal_fraction')}\n"
        )
        lines += [f"**{t.title}**\n\n{t.markdown()}" for t in module(topic).tables(section)]
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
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
    parser.add_argument("--nets-variants", default=None, help="DispNet variants of the nets topic")
    parser.add_argument("--train-variants", default=None, help="d_dis_p switches of the train topic")
    parser.add_argument("--train-runs", type=int, default=3, help="processes per headline training case")
    parser.add_argument("--no-paper-size", action="store_true", help="skip the 256x512 training case")
    parser.add_argument("--markdown", action="store_true", help="print the README tables and exit")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    started = time.perf_counter()
    args = parse_args(argv)
    if args.markdown:
        print(markdown(bc.read_json(args.out or bc.DEFAULT_RESULTS)))
        return
    topics = [t.strip() for t in args.only.split(",") if t.strip()]
    unknown = sorted(set(topics) - set(TOPICS))
    if unknown:
        raise SystemExit(f"run_all.py: unknown topic(s) {unknown}; choose from {','.join(TOPICS)}")
    out_path = args.out if args.out is not None else (None if args.quick else bc.DEFAULT_RESULTS)
    load = bc.load_average()
    if load and load[0] > bc.QUIET_LOAD:
        print(f"warning: load average {load} — timings on a shared machine are not headline figures")

    # Merge into the existing file so that `--only X` refreshes one topic and keeps the others.
    results: dict[str, Any] = bc.read_json(out_path) if out_path is not None else {}
    results["machine"] = bc.machine_info()
    results["quick"] = args.quick
    results.setdefault("commands", {})
    options: dict[str, dict[str, Any]] = {
        "nets": {"variants": args.nets_variants.split(",")} if args.nets_variants else {},
        "train": {
            "paper_size": not args.no_paper_size,
            "runs": args.train_runs,
            **({"variants": [v for v in args.train_variants.split(",") if v]} if args.train_variants else {}),
        },
    }
    for topic in (t for t in TOPICS if t in topics):
        topic_started = time.perf_counter()
        usage = bc.Usage()
        print(f"== {topic} ==", flush=True)
        section = module(topic).run(quick=args.quick, repeats=args.repeats, **options.get(topic, {}))
        section["seconds"] = time.perf_counter() - topic_started
        section["usage"] = usage.report()
        section["measured_at_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        results[topic] = section
        results["commands"][topic] = bc.command_line()
        results.update(headline(results))
        bc.show(module(topic).tables(section))
        if topic == list(TOPICS)[-1] and set(TOPICS) <= set(topics):
            results["bench_seconds"] = time.perf_counter() - started
            results["commands"]["bench_seconds"] = bc.command_line()
            results.update(headline(results))
        if out_path is not None:  # write after every topic: a crash later keeps what was measured
            bc.write_results(out_path, results)
    results["machine"]["load_average_end"] = bc.load_average()
    results.update(headline(results))
    bc.show([targets_table(results)])
    if out_path is not None:
        bc.write_results(out_path, results)
        print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
