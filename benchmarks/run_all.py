"""Run every benchmark topic, print the tables and the issue's targets, write ``benchmarks/results.json``.

    python benchmarks/run_all.py                 # everything (~15-20 min on an idle 2-core CPU)
    python benchmarks/run_all.py --only nets,eval
    python benchmarks/run_all.py --quick         # smoke run: tiny sizes, prints only (or --out FILE)
    nox -s bench [-- --only train]

Topics: ``nets`` (FLOPs, params, matmul peak, DispNet inference variants), ``train`` (full step vs bare
nets, loss prototypes), ``loader`` (DataLoader throughput vs the step rate), ``eval`` (Eigen GT
generation + metrics), ``kitti`` (decode and loader workers at KITTI's 375x1242, the KITTI-shaped world,
eval.py over all 697 Eigen lines; ``bench_kitti.py``). ``--only`` merges the new sections into the
existing results file, so topics can be re-measured one at a time; the headline keys are recomputed
from whatever sections the file holds.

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
import bench_kitti
import bench_loader
import bench_nets
import bench_train

TOPICS = ("nets", "train", "loader", "eval", "kitti")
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
    out["step_overhead_d_dis_p_default"] = train.get("step_overhead_d_dis_p_default")
    out["step_overhead_d_dis_p_256x512"] = train.get("step_overhead_d_dis_p_256x512")
    out["step_overhead_d_dis_p_256x512_case"] = train.get("paper_size_case")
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


def markdown(results: dict[str, Any]) -> str:
    """The README's results tables (Markdown) from a results file, each row with its command."""
    m = results.get("machine", {})
    cmd = results.get("commands", {})
    lines = [
        f"Machine: {m.get('cpu')}, {m.get('cores')} cores, torch {m.get('torch')} "
        f"({m.get('torch_threads')} threads, {m.get('cpu_capability')}), numpy {m.get('numpy')}; "
        f"load average {m.get('load_average')} at the start, {m.get('load_average_end')} at the end "
        f"({m.get('time_utc')}).",
        "",
        "| figure | value | target | met | command | load after |",
        "|---|---|---|---|---|---|",
    ]
    topic_of = {
        "dispnet_matmul_fraction": "nets",
        "step_overhead_d_dis_p": "train",
        "loader_over_step_rate": "loader",
        "eigen_eval_seconds": "eval",
    }
    for key, t in results.get("targets", {}).items():
        topic = topic_of[key]
        met = {True: "yes", False: "**no**", None: "-"}[t["met"]]
        load = results.get(topic, {}).get("load_average_after")
        lines.append(
            f"| `{key}` | {bc.fmt(t['value'])} | {t['target']} | {met} | `{cmd.get(topic, '-')}` | {load} |"
        )
    nets = results.get("nets", {})
    if nets:
        mm = nets["matmul"]
        size = "x".join(str(v) for v in nets.get("size", [256, 512]))
        lines += [
            "",
            f"`{cmd.get('nets')}` — fp32 `torch.mm` {bc.fmt(mm.get('fp32_gflops'))} GFLOP/s, "
            f"bf16 {bc.fmt(mm.get('bf16_gflops'))} GFLOP/s; "
            f"DispNet {bc.fmt(nets['dispnet_gflops_per_image'])} "
            f"GFLOPs/image at {size}.",
            "",
            f"| net | params | GFLOPs ({size}, b1) |",
            "|---|---|---|",
        ]
        lines += [f"| {n} | {s['params']:,} | {bc.fmt(s['gflops'])} |" for n, s in nets["nets"].items()]
        lines += [
            "",
            "| DispNet variant | batch | latency ms | img/s | GFLOP/s | ÷ fp32 matmul | max abs diff vs fp32 "
            "| peak RSS MB |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for variant, res in nets["inference"].items():
            if "error" in res:
                lines.append(f"| {variant} | error: {res['error'].splitlines()[0][:80]} | | | | | | |")
                continue
            for bk, c in res.items():
                if bk.startswith("b") and isinstance(c, dict):
                    lines.append(
                        f"| {variant} | {bk[1:]} | {bc.fmt(c['latency_ms'])} | {bc.fmt(c['images_per_s'])} | "
                        f"{bc.fmt(c['achieved_gflops'])} | {bc.fmt(c.get('fraction_of_fp32_matmul'))} | "
                        f"{bc.fmt(c.get('max_abs_diff_vs_fp32'))} | {c['peak_rss_mb']} |"
                    )
    train = results.get("train", {})
    if train:
        lines += [
            "",
            f"`{cmd.get('train')}`",
            "",
            "| training case | full step ms | bare f+b ms | Adam ms | full/bare | full/(bare+Adam) "
            "| samples/s | peak RSS MB |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for key, c in train["cases"].items():
            if "error" in c:
                lines.append(f"| {key} | error: {c['error'].splitlines()[0][:80]} | | | | | | |")
                continue
            bare, adam = c.get("bare", {}), c.get("adam", {})
            runs = [r["overhead"] for r in c.get("runs", []) if r.get("overhead") is not None]
            spread = f" (runs: {', '.join(bc.fmt(v) for v in runs)})" if runs else ""
            lines.append(
                f"| {key} | {bc.fmt(c['full']['median_s'] * 1e3)} | "
                f"{bc.fmt(bare['median_s'] * 1e3) if bare else '-'} | "
                f"{bc.fmt(adam['median_s'] * 1e3) if adam else '-'} | {bc.fmt(c.get('overhead'))}{spread} | "
                f"{bc.fmt(c.get('overhead_vs_bare_plus_adam'))} | {bc.fmt(c['samples_per_s'])} | "
                f"{c['peak_rss_mb_full']} |"
            )
        lines += [
            "",
            "| function → alternative | function ms | alternative ms | speed-up "
            "| max abs diff (out / grad) |",
            "|---|---|---|---|---|",
        ]
        for key, p in train.get("prototypes", {}).items():
            if "error" in p:
                continue
            for name, q in p["alternatives"].items():
                lines.append(
                    f"| {name} ({key}, fwd+bwd) | {bc.fmt(q['reference']['median_s'] * 1e3)} | "
                    f"{bc.fmt(q['alternative']['median_s'] * 1e3)} | {bc.fmt(q['speedup'])} | "
                    f"{bc.fmt(q['max_abs_diff'])} / {bc.fmt(q['max_abs_grad_diff'])} |"
                )
    loader = results.get("loader", {})
    if loader:
        lines += [
            "",
            f"`{cmd.get('loader')}`",
            "",
            "| loader case | workers | samples/s | epoch 2 | no aug | aug ms/batch | step samples/s "
            "| loader/step | RSS main / worker MB |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for key, c in loader["cases"].items():
            if "error" in c:
                lines.append(f"| {key} | error | | | | | | | |")
                continue
            lines.append(
                f"| {key} | {c['num_workers']} | {bc.fmt(c['samples_per_s'])} | "
                f"{bc.fmt(c['epoch2_samples_per_s'])} | "
                f"{bc.fmt(c['loader_only_samples_per_s'])} | {bc.fmt(c['augment_ms_per_batch'])} | "
                f"{bc.fmt(c.get('step_samples_per_s'))} | {bc.fmt(c.get('loader_over_step_rate'))} | "
                f"{c['peak_rss_mb_main']} / {c['peak_rss_mb_worker']} |"
            )
    ev = results.get("eval", {}).get("case", {})
    if ev and "error" not in ev:
        k, p = ev.get("kitti_scale", {}), ev["prototype"]
        lines += [
            "",
            f"`{cmd.get('eval')}`",
            "",
            "| evaluation | GT s | eval s | GT + eval s | prototype GT s | prototype eval s "
            "| prototype total s |",
            "|---|---|---|---|---|---|---|",
            f"| {ev['preset']}: {ev['frames']} frames, GT {ev['gt_shape'][0]}x{ev['gt_shape'][1]}, "
            f"{ev['points_per_scan']:.0f} points/scan | {bc.fmt(ev['gt_seconds'])} | "
            f"{bc.fmt(ev['eval_seconds'])} | "
            f"{bc.fmt(ev['eigen_eval_seconds'])} | {bc.fmt(p['gt_seconds'])} | {bc.fmt(p['eval_seconds'])} | "
            f"{bc.fmt(p['eigen_eval_seconds'])} |",
        ]
        if k:
            lines.append(
                f"| KITTI size: {k['frames_measured']} frames scaled to 697, "
                f"GT {k['gt_shape'][0]}x{k['gt_shape'][1]}, {k['points_per_scan']} points/scan | "
                f"{bc.fmt(k['gt_seconds_697'])} | {bc.fmt(k['eval_seconds_697'])} | "
                f"{bc.fmt(k['eigen_eval_seconds_697'])} | {bc.fmt(k['prototype_gt_seconds_697'])} | "
                f"{bc.fmt(k['prototype_eval_seconds_697'])} | "
                f"{bc.fmt(k['prototype_gt_seconds_697'] + k['prototype_eval_seconds_697'])} |"
            )
        g = ev["gt_cache"]
        lines += [
            "",
            f"GT cache (`export_gt_depths` / `load_gt_depths`): export {bc.fmt(g['export_seconds'])} s, load "
            f"{bc.fmt(g['load_seconds'])} s, {g['bytes'] / 2**20:.1f} MiB; "
            f"evaluation peak RSS {ev['peak_rss_mb']} MB, "
            f"one frame's GT generation {bc.fmt(ev['gt_frame_tracemalloc_peak_mb'])} MiB (tracemalloc).",
        ]
    return "\n".join(lines)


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
    parser.add_argument(
        "--nets-variants",
        default=None,
        help=f"DispNet variants of the nets topic (default all: {','.join(bench_nets.VARIANTS)})",
    )
    parser.add_argument(
        "--train-variants",
        default=None,
        help=f"d_dis_p switches of the train topic (default all: {','.join(bench_train.VARIANTS)})",
    )
    parser.add_argument("--no-paper-size", action="store_true", help="skip the 256x512 training case")
    parser.add_argument(
        "--train-runs",
        type=int,
        default=1,
        help="measure each d_dis_p training case this many times (separate processes); report the median run",
    )
    parser.add_argument(
        "--markdown", action="store_true", help="print the README tables of the results file and exit"
    )
    args = parser.parse_args()
    if args.markdown:
        print(markdown(bc.read_json(args.out or bc.DEFAULT_RESULTS)))
        return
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
    modules = {
        "nets": bench_nets,
        "train": bench_train,
        "loader": bench_loader,
        "eval": bench_eval,
        "kitti": bench_kitti,
    }
    for topic in TOPICS:
        if topic not in topics:
            continue
        started = time.perf_counter()
        print(f"== {topic} ==", flush=True)
        kwargs: dict[str, Any] = {"quick": args.quick, "repeats": args.repeats}
        if topic == "nets" and args.nets_variants:
            kwargs["variants"] = args.nets_variants.split(",")
        if topic == "train":
            kwargs["paper_size"] = not args.no_paper_size
            kwargs["runs"] = args.train_runs
            if args.train_variants is not None:
                kwargs["variants"] = [v for v in args.train_variants.split(",") if v]
        section = modules[topic].run(**kwargs)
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
