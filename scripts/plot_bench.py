#!/usr/bin/python3
"""Throughput against batch size for every solver and device, from the benchmarks' JSON.

    /usr/bin/python3 scripts/plot_bench.py --peers peers.json --retarget retarget.json \
        --out docs/bench.png

--peers takes bench_peers' output (IK frame-solves/s of massreach and KDL against frames per
batch, one panel per job: friendly, hard), --retarget bench_retarget's (decode points/s against points per batch, with the memcpy
bound: memcpy bytes/s over the 12 bytes a point writes). Either may be left out. --rate cpu plots
work per CPU second of the whole process instead of per wall second (what stays meaningful on a
loaded machine; the memcpy bound is then one thread's bytes per CPU second). Uses Debian's python3-matplotlib and
python3-numpy.
"""
import argparse
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

BYTES_PER_POINT = 12.0  # bench_common.hpp kDecodeBytesPerPoint


def device_label(report, name):
    device = report.get("devices", {}).get(name)
    return f"{name} ({device})" if device and not name.startswith("kdl") else name


def plot_peers_job(ax, report, job, rate):
    sizes = report["jobs"][job]["sizes"]
    names = list(sizes[0]["solvers"].keys())
    for name in names:
        x = np.array([s["frames"] for s in sizes if name in s["solvers"]], dtype=float)
        key = "frame_solves_per_cpu_s" if rate == "cpu" else "frame_solves_per_s"
        y = np.array([s["solvers"][name][key] for s in sizes if name in s["solvers"]],
                     dtype=float)
        style = "--" if name.startswith("kdl") else "-"
        ax.loglog(x, y, style, marker="o", label=device_label(report, name))
    ax.set_xlabel("frames per batch")
    ax.set_ylabel("IK frame-solves / CPU s" if rate == "cpu" else "IK frame-solves / s")
    ax.set_title(f"IK, 7-DOF arm, warm-started reaches: {job} job")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def peers_panels(report):
    """One drawing function per job in bench_peers' report."""
    return [lambda ax, rate, job=job: plot_peers_job(ax, report, job, rate)
            for job in report["jobs"]]


def retarget_panels(report):
    return [lambda ax, rate: plot_retarget(ax, report, rate)]


def plot_retarget(ax, report, rate):
    sizes = report["sizes"]
    names = [k for k in sizes[0].keys() if k != "points"]
    for name in names:
        x = np.array([s["points"] for s in sizes], dtype=float)
        key = "points_per_cpu_s" if rate == "cpu" else "points_per_s"
        y = np.array([s[name][key] for s in sizes], dtype=float)
        ax.loglog(x, y, marker="o", label=device_label(report, name))
    limits = report.get("limits", {})
    copy = limits.get("memcpy_bytes_per_cpu_s" if rate == "cpu" else "memcpy_bytes_per_s", {})
    which = "one_thread" if rate == "cpu" else "all_threads"
    if which in copy:
        bound = copy[which] / BYTES_PER_POINT
        ax.axhline(bound, color="k", linestyle=":",
                   label=f"memcpy bound ({which.replace('_', ' ')})")
        ax.axhline(0.5 * bound, color="grey", linestyle=":", label="50% of memcpy bound")
    ax.set_xlabel("points per batch")
    ax.set_ylabel("decoded points / CPU s" if rate == "cpu" else "decoded points / s")
    ax.set_title("retarget decode")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peers", help="bench_peers JSON")
    parser.add_argument("--retarget", help="bench_retarget JSON")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--rate", choices=("wall", "cpu"), default="wall",
                        help="work per wall second (default) or per CPU second")
    args = parser.parse_args()
    inputs = [(path, panels) for path, panels in ((args.peers, peers_panels),
                                                   (args.retarget, retarget_panels)) if path]
    if not inputs:
        sys.exit("plot_bench.py: give --peers and/or --retarget")
    draws = []
    for path, panels in inputs:
        try:
            with open(path) as f:
                draws += [(path, draw) for draw in panels(json.load(f))]
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"plot_bench.py: {path}: {e}")
    fig, axes = plt.subplots(1, len(draws), figsize=(6.5 * len(draws), 4.8), squeeze=False)
    for ax, (path, draw) in zip(axes[0], draws):
        try:
            draw(ax, args.rate)
        except (ValueError, KeyError, IndexError) as e:
            sys.exit(f"plot_bench.py: {path}: {e}")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
