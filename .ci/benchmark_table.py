#!/usr/bin/env python3
"""Runs every Google Benchmark binary of a build and tabulates median times against budgets.

Each binary under BUILD/tests/benchmarks (one per sphere_add_benchmark line of
tests/benchmarks/CMakeLists.txt) runs with JSON output. A benchmark's budget is the counter whose
name starts with "budget_" (budget_ms, budget_s, budget_ms_per_frame ... as printed by the
binaries, from ../shared/docs/design.md). The median is the "median" aggregate when the binary
repeats (Repetitions or --repetitions), else the single run. A verdict is given when the budget's
unit is a time unit; it judges CPU time, because the machine is shared and wall time charges a
benchmark for other processes' load (both are shown), except for multi-threaded benchmarks
(UseRealTime), which are judged on wall time.

usage: benchmark_table.py BUILD_DIR SOURCE_DIR OUT.md OUT.json [--repetitions N] [--min-time S]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import time

UNIT_SECONDS = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def benchmark_targets(source_dir):
    path = os.path.join(source_dir, "tests", "benchmarks", "CMakeLists.txt")
    with open(path) as f:
        text = f.read()
    # Skip the function definition itself.
    return [m for m in re.findall(r"^\s*sphere_add_benchmark\((\w+)", text, re.M)]


def budget_of(entry):
    for key, value in entry.items():
        if key.startswith("budget_") and isinstance(value, (int, float)):
            return key, float(value)
    return None, None


def basis(entry):
    # Multi-threaded benchmarks measure wall time (UseRealTime adds "/real_time" to the name);
    # the others are judged on CPU time, because the machine is shared.
    return "real_time" if "/real_time" in entry.get("name", "") else "cpu_time"


def verdict(entry, budget_key, budget):
    if budget_key is None:
        return "no budget printed"
    unit = entry.get("time_unit", "ns")
    # budget_ms, budget_ms_per_frame, budget_frame_ns, budget_s: the unit is one of the words.
    words = [w for w in budget_key[len("budget_"):].split("_") if w in UNIT_SECONDS]
    if not words:
        return "unit not comparable"
    budget_in_unit = budget * UNIT_SECONDS[words[0]] / UNIT_SECONDS[unit]
    measured = entry[basis(entry)]
    ratio = measured / budget_in_unit if budget_in_unit > 0 else float("inf")
    return ("within" if measured <= budget_in_unit else "OVER") + " (%.2fx budget, %s)" % (
        ratio, "wall" if basis(entry) == "real_time" else "CPU")


def run_binary(path, repetitions, min_time):
    cmd = [path, "--benchmark_format=json", "--benchmark_repetitions=%d" % repetitions,
           "--benchmark_report_aggregates_only=true", "--benchmark_min_time=%g" % min_time]
    start = time.time()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise RuntimeError("%s exited %d: %s" % (path, proc.returncode, proc.stderr[-400:]))
    return json.loads(proc.stdout), time.time() - start


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("build_dir")
    parser.add_argument("source_dir")
    parser.add_argument("out_md")
    parser.add_argument("out_json")
    parser.add_argument("--repetitions", type=int, default=3)
    parser.add_argument("--min-time", type=float, default=0.2)
    args = parser.parse_args()

    rows, failures, context = [], [], None
    for target in benchmark_targets(args.source_dir):
        path = os.path.join(args.build_dir, "tests", "benchmarks", target)
        if not os.access(path, os.X_OK):
            failures.append("%s: not built" % target)
            continue
        try:
            report, seconds = run_binary(path, args.repetitions, args.min_time)
        except (RuntimeError, json.JSONDecodeError) as error:
            failures.append("%s: %s" % (target, error))
            continue
        print("%s: %.0f s" % (target, seconds), file=sys.stderr)
        context = context or report.get("context")
        for entry in report["benchmarks"]:
            is_median = entry.get("aggregate_name") == "median"
            is_single = entry.get("run_type") == "iteration" and not any(
                e.get("run_name") == entry.get("run_name") and e.get("run_type") == "aggregate"
                for e in report["benchmarks"])
            if not (is_median or is_single):
                continue
            key, budget = budget_of(entry)
            rows.append({
                "binary": target,
                "benchmark": entry.get("run_name", entry["name"]),
                "statistic": "median of %d" % entry.get("repetitions", 1) if is_median else "1 run",
                "real_time": entry["real_time"],
                "cpu_time": entry["cpu_time"],
                "time_unit": entry.get("time_unit", "ns"),
                "budget_counter": key,
                "budget": budget,
                "verdict": verdict(entry, key, budget),
            })

    with open(args.out_json, "w") as f:
        json.dump({"context": context, "rows": rows, "failures": failures}, f, indent=1)
    lines = ["| binary | benchmark | statistic | CPU time | wall time | budget | verdict |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        budget = "%g (%s)" % (r["budget"], r["budget_counter"]) if r["budget_counter"] else "-"
        lines.append("| %s | %s | %s | %.4g %s | %.4g %s | %s | %s |" % (
            r["binary"], r["benchmark"], r["statistic"], r["cpu_time"], r["time_unit"],
            r["real_time"], r["time_unit"], budget, r["verdict"]))
    for failure in failures:
        lines.append("| %s | - | - | - | - | - | FAILED |" % failure)
    with open(args.out_md, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
