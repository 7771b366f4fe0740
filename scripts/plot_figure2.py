#!/usr/bin/python3
"""Draws the paper's Figure 2 from `massreach experiment figure2 --out DIR`.

Reads DIR/metrics.json, DIR/demo.npy and each frame's DIR/<frame>/hand.npy; writes a PNG with
the four replayed hand paths per frame (object-shoulder left, object-hand right), the
demonstration, the virtual human's hand at the start and the object positions.

    /usr/bin/python3 scripts/plot_figure2.py DIR [--out DIR/figure2.png]
"""
import argparse
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the file backend)
import numpy as np  # noqa: E402

FRAMES = [("object-shoulder", "object-shoulder frame"), ("object-hand", "object-hand frame")]
COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red"]


def world_to_plot(points):
    """massreach is +Y up; matplotlib's 3-D axes are +Z up: plot (x, z, y)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p[:, 0], p[:, 2], p[:, 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", help="the experiment's result directory")
    parser.add_argument("--out", help="PNG to write (default DIR/figure2.png)")
    args = parser.parse_args()
    out = args.out or os.path.join(args.dir, "figure2.png")

    with open(os.path.join(args.dir, "metrics.json")) as f:
        metrics = json.load(f)
    demo = np.load(os.path.join(args.dir, metrics["demo"]["file"]))
    start = metrics["virtual_human"]["hand"]
    shoulder = metrics["virtual_human"]["shoulder"]

    fig = plt.figure(figsize=(12, 5.6))
    everything = [demo, np.array([start, shoulder])]
    axes = []
    for column, (frame, title) in enumerate(FRAMES):
        info = metrics["frames"][frame]
        hand = np.load(os.path.join(args.dir, info["dir"], "hand.npy"))
        ax = fig.add_subplot(1, 2, column + 1, projection="3d")
        axes.append(ax)
        ax.plot(*world_to_plot(demo), color="black", linestyle="--", linewidth=1.5,
                label="demonstration, placed on the virtual human")
        ax.scatter(*world_to_plot(metrics["demo"]["object"]), color="black", marker="s", s=40,
                   label="demonstrated object")
        largest_gap = 0.0
        for i, replay in enumerate(info["replays"]):
            first = replay["frame_offset"]
            path = hand[first:first + replay["frames"]]
            everything.append(path)
            colour = COLOURS[i % len(COLOURS)]
            ax.plot(*world_to_plot(path), color=colour, linewidth=2,
                    label="replay %d" % (i + 1))
            ax.scatter(*world_to_plot(path[0]), color=colour, marker="o", s=25)
            ax.scatter(*world_to_plot(replay["object"]), color=colour, marker="s", s=60,
                       edgecolors="black")
            largest_gap = max(largest_gap, replay["start_gap"])
        ax.scatter(*world_to_plot(start), color="magenta", marker="*", s=220, edgecolors="black",
                   label="hand at the start", zorder=5)
        ax.scatter(*world_to_plot(shoulder), color="grey", marker="^", s=60, label="shoulder")
        ax.set_title("%s\nlargest start gap %.3f m" % (title, largest_gap))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z, forward (m)")
        ax.set_zlabel("y, up (m)")
        ax.view_init(elev=18, azim=-70)

    points = np.concatenate(everything)
    low, high = points.min(axis=0), points.max(axis=0)
    centre, half = (low + high) / 2, (high - low).max() / 2 + 0.03
    for ax in axes:
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[2] - half, centre[2] + half)
        ax.set_zlim(centre[1] - half, centre[1] + half)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.05, 1.0), fontsize=8)
    fig.suptitle("One recorded reach (%s) replayed to four new object positions (Ben Amor et al. "
                 "2007, Fig. 2)" % metrics["demo"]["name"])
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
