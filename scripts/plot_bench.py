#!/usr/bin/python3
"""Throughput against batch size for every solver and device, from the benchmarks' JSON.

    /usr/bin/python3 scripts/plot_bench.py --peers peers.json --retarget retarget.json \
        --out docs/bench.png

--peers takes bench_peers' output (IK frame-solves/s of massreach and KDL against frames per
batch), --retarget bench_retarget's (decode points/s against points per batch, with the memcpy
bound: memcpy bytes/s over the 12 bytes a point writes). Either may be left out. Uses Debian's
python3-matplotlib and python3-numpy.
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


def plot_peers(ax, report):
    sizes = report["sizes"]
    names = list(sizes[0]["solvers"].keys())
    for name in names:
        x = np.array([s["frames"] for s in sizes if name in s["solvers"]], dtype=float)
        y = np.array([s["solvers"][name]["frame_solves_per_s"] for s in sizes
                      if name in s["solvers"]], dtype=float)
        style = "--" if name.startswith("kdl") else "-"
        ax.loglog(x, y, style, marker="o", label=device_label(report, name))
    ax.set_xlabel("frames per batch")
    ax.set_ylabel("IK frame-solves / s")
    ax.set_title("IK, 7-DOF arm, warm-started reaches")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def plot_retarget(ax, report):
    sizes = report["sizes"]
    names = [k for k in sizes[0].keys() if k != "points"]
    for name in names:
        x = np.array([s["points"] for s in sizes], dtype=float)
        y = np.array([s[name]["points_per_s"] for s in sizes], dtype=float)
        ax.loglog(x, y, marker="o", label=device_label(report, name))
    limits = report.get("limits", {})
    copy = limits.get("memcpy_bytes_per_s", report.get("memcpy_bytes_per_s", {}))
    if "all_threads" in copy:
        bound = copy["all_threads"] / BYTES_PER_POINT
        ax.axhline(bound, color="k", linestyle=":", label="memcpy bound (all threads)")
        ax.axhline(0.5 * bound, color="grey", linestyle=":", label="50% of memcpy bound")
    ax.set_xlabel("points per batch")
    ax.set_ylabel("decoded points / s")
    ax.set_title("retarget decode")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peers", help="bench_peers JSON")
    parser.add_argument("--retarget", help="bench_retarget JSON")
    parser.add_argument("--out", required=True, help="PNG to write")
    args = parser.parse_args()
    panels = [(path, draw) for path, draw in ((args.peers, plot_peers),
                                              (args.retarget, plot_retarget)) if path]
    if not panels:
        sys.exit("plot_bench.py: give --peers and/or --retarget")
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.8), squeeze=False)
    for ax, (path, draw) in zip(axes[0], panels):
        try:
            with open(path) as f:
                report = json.load(f)
            draw(ax, report)
        except (OSError, ValueError, KeyError, IndexError) as e:
            sys.exit(f"plot_bench.py: {path}: {e}")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
