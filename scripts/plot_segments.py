#!/usr/bin/python3
"""Plots what `massreach segment --profile P.csv` saw: the smoothed effector speed and the
shoulder-to-effector extension of a take, with the reaches it found shaded.

    /usr/bin/python3 scripts/plot_segments.py P.csv OUT.png [--title TEXT] [--from S --to S]
"""
import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_profile(path):
    rows = {"time": [], "speed": [], "extension": [], "reach": []}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rows["time"].append(float(row["time"]))
            rows["speed"].append(float(row["speed"]))
            rows["extension"].append(float(row["extension"]))
            rows["reach"].append(int(row["reach"]))
    return rows


def reach_spans(time, reach):
    """(start, end) times of each run of frames that belong to one reach."""
    spans = []
    for i, r in enumerate(reach):
        if r < 0:
            continue
        if spans and spans[-1][0] == r:
            spans[-1][2] = time[i]
        else:
            spans.append([r, time[i], time[i]])
    return [(start, end) for _, start, end in spans]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("profile")
    parser.add_argument("out")
    parser.add_argument("--title", default="")
    parser.add_argument("--from", dest="start", type=float, default=None)
    parser.add_argument("--to", dest="end", type=float, default=None)
    args = parser.parse_args()

    p = read_profile(args.profile)
    spans = reach_spans(p["time"], p["reach"])
    fig, (speed, extension) = plt.subplots(2, 1, sharex=True, figsize=(12, 5.5))
    speed.plot(p["time"], p["speed"], lw=0.8, color="tab:blue")
    speed.set_ylabel("effector speed (m/s)")
    extension.plot(p["time"], p["extension"], lw=0.8, color="tab:green")
    extension.set_ylabel("shoulder to effector (m)")
    extension.set_xlabel("time (s)")
    for axis in (speed, extension):
        for start, end in spans:
            axis.axvspan(start, end, color="tab:orange", alpha=0.3, lw=0)
        axis.grid(alpha=0.3)
    speed.set_title(args.title or f"{args.profile}: {len(spans)} reaches (shaded)")
    if args.start is not None or args.end is not None:
        speed.set_xlim(args.start, args.end)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
