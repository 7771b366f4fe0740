#!/usr/bin/python3
"""The README's benchmark tables and goal figures, from one run of its reproduce command.

    /usr/bin/python3 scripts/bench_tables.py --peers peers.json --retarget retarget.json \
        --no-repairs peers-no-repairs.json [--clips 3000]

Prints, as Markdown: bench_peers' friendly and hard jobs at --clips clips (the hard table with the
--no-repairs run's massreach rows beside the default's), the decode table of bench_retarget, and
the issue-12 goal figures (ratios to KDL LMA on one thread, to the CPU reference on all threads,
fractions of the FP32 peak and of memcpy, and the repairs' share of the hard job's wall time and
kernel iterations with the anchors the reach map ruled out, where Vulkan's row reports them).
Every figure is read from the JSON, none computed from another run.
"""
import argparse
import json

SOLVERS = [
    ("vulkan", "massreach Vulkan (lavapipe)"),
    ("cpu-1-thread", "massreach CPU reference, 1 thread"),
    ("cpu-all-threads", "massreach CPU reference, {threads} threads"),
    ("kdl-lma-1-thread", "KDL LMA, 1 thread (no limits)"),
    ("kdl-lma-all-threads", "KDL LMA, {threads} threads (no limits)"),
    ("kdl-nr-jl-1-thread", "KDL NR_JL, 1 thread"),
    ("kdl-nr-jl-all-threads", "KDL NR_JL, {threads} threads"),
]
MASSREACH = ("vulkan", "cpu-1-thread", "cpu-all-threads")


def rate(x):
    return f"{x:.2e}".replace("e+0", "e").replace("e-0", "e-")


def percent(x):
    return "100%" if x == 1.0 else f"{100 * x:.1f}%"


def error(metres):
    return f"{metres * 1e3:.3f} mm" if metres < 1e-3 else f"{metres:.3f} m"


def size(report, clips):
    """Each job's run of `clips` clips."""
    runs = {name: [s for s in job["sizes"] if s["clips"] == clips]
            for name, job in report["jobs"].items()}
    if not all(runs.values()):
        raise SystemExit(f"no run of {clips} clips in the report")
    return {name: found[0] for name, found in runs.items()}


def row(label, r, hard):
    cells = [label, rate(r["frame_solves_per_s"]), rate(r["frame_solves_per_cpu_s"]),
             f"{r['cpu_time_ratio_to_kdl_lma_1_thread']:.3g}; {r['ratio_to_kdl_lma_1_thread']:.3g}"]
    if hard:
        def all_and_reachable(key):
            return (f"{percent(r[key])}; {percent(r['reachable_' + key])}; "
                    f"{percent(r['limits_reachable_' + key])}")

        cells += [percent(r["fraction_converged"]), all_and_reachable("fraction_within_1mm"),
                  all_and_reachable("fraction_within_0.1mm"), error(r["reachable_max_error_m"]),
                  percent(r["fraction_within_limits"])]
    else:
        cells += [percent(r["fraction_within_1mm"]), percent(r["fraction_within_0.1mm"]),
                  error(r["max_error_m"]), percent(r["fraction_within_limits"])]
    return "| " + " | ".join(cells) + " |"


def table(job, threads, hard, no_repairs=None):
    accuracy = (" converged | within 1 mm (all; reachable; limits-reachable) |"
                " within 0.1 mm (all; reachable; limits-reachable) |"
                " max error (reachable) | joints inside the limits |" if hard
                else " within 1 mm | within 0.1 mm | max error | joints inside the limits |")
    head = ("| solver | frame-solves/s (wall) | per CPU second |"
            " x KDL LMA 1 thread (CPU time; wall) |" + accuracy)
    lines = [head, "|" + " --- |" * head.count(" |")]
    for key, label in SOLVERS:
        lines.append(row(label.format(threads=threads), job["solvers"][key], hard))
        if no_repairs and key == MASSREACH[-1]:
            for k, lab in SOLVERS[:3]:
                lines.append(row(lab.format(threads=threads) + ", `--ik-repairs 0`",
                                 no_repairs["solvers"][k], hard))
    return "\n".join(lines)


def decode_table(report):
    lines = ["| points | Vulkan (lavapipe) | CPU reference 1 thread | "
             f"CPU reference {report['threads']} threads |", "| --- | --- | --- | --- |"]
    for s in report["sizes"]:
        cells = [f"10^{len(str(s['points'])) - 1}"]
        for key in ("vulkan", "cpu-1-thread", "cpu-all-threads"):
            r = s[key]
            cells.append(f"{rate(r['points_per_cpu_s'])} ({rate(r['points_per_s'])}), "
                         f"{100 * r['cpu_time_fraction_of_memcpy']:.0f}%")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def goals(jobs, no_repairs, decode):
    def vs_cpu(job, per):
        v, c = job["solvers"]["vulkan"], job["solvers"]["cpu-all-threads"]
        return v[per] / c[per]

    out = []
    for name, job in [("friendly", jobs["friendly"]), ("hard", jobs["hard"]),
                      ("hard --ik-repairs 0", no_repairs)]:
        if job is None:
            continue
        v = job["solvers"]["vulkan"]
        out.append(f"{name}: {v['ratio_to_kdl_lma_1_thread']:.1f}x KDL LMA 1 thread "
                   f"({v['cpu_time_ratio_to_kdl_lma_1_thread']:.1f}x per CPU second); "
                   f"{vs_cpu(job, 'frame_solves_per_s'):.2f}x the CPU reference on all threads "
                   f"({vs_cpu(job, 'frame_solves_per_cpu_s'):.2f}x); FP32 peak "
                   f"{100 * v['fraction_of_fp32_peak']:.1f}% "
                   f"({100 * v['cpu_time_fraction_of_core_fp32_peak']:.1f}% of a core); "
                   f"reachable within 1 mm {percent(v['reachable_fraction_within_1mm'])}, "
                   f"limits-reachable {percent(v['limits_reachable_fraction_within_1mm'])}; "
                   f"{v['flops_per_frame']:.0f} FLOPs a frame"
                   + (f"; repairs {100 * v['repairs']['fraction_of_wall']:.0f}% of the wall time, "
                      f"{100 * v['repairs']['fraction_of_kernel_iterations']:.0f}% of the kernel's "
                      f"iterations, {v['repairs']['anchors_ruled_out']} of "
                      f"{v['repairs']['anchors'] + v['repairs']['anchors_ruled_out']} anchors "
                      "ruled out by the reach map" if "repairs" in v else ""))
    largest = decode["sizes"][-1]
    v, c = largest["vulkan"], largest["cpu-all-threads"]
    out.append(f"decode at {largest['points']} points: {100 * v['fraction_of_memcpy']:.0f}% of "
               f"memcpy ({100 * v['cpu_time_fraction_of_memcpy']:.0f}% per CPU second); "
               f"{v['points_per_s'] / c['points_per_s']:.2f}x the CPU reference on all threads "
               f"({v['points_per_cpu_s'] / c['points_per_cpu_s']:.2f}x)")
    return "\n".join(out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peers", required=True)
    parser.add_argument("--retarget", required=True)
    parser.add_argument("--no-repairs")
    parser.add_argument("--clips", type=int, default=3000)
    args = parser.parse_args()
    peers = json.load(open(args.peers))
    decode = json.load(open(args.retarget))
    jobs = size(peers, args.clips)
    no_repairs = size(json.load(open(args.no_repairs)), args.clips)["hard"] if args.no_repairs \
        else None
    threads = peers["threads"]
    kdl = [jobs[j]["solvers"]["kdl-lma-1-thread"]["frame_solves_per_s"] for j in jobs]
    print(f"{args.clips} clips; KDL LMA 1 thread {', '.join(rate(k) for k in kdl)} frame-solves/s"
          + (f" ({rate(no_repairs['solvers']['kdl-lma-1-thread']['frame_solves_per_s'])} in the "
             "--ik-repairs 0 run)" if no_repairs else ""))
    for name in ("friendly", "hard"):
        job = jobs[name]
        search = job["limits_reachable_search"]
        print(f"\n{name}: {job['frames']} frames, {job['reachable_frames']} reachable, "
              f"{job['limits_reachable_frames']} limits-reachable (the search found "
              f"{search['frames_found']} of the {search['frames_searched']} no solver reached, and "
              f"{search['witnessed_frames_found']} of {search['witnessed_frames_sampled']} "
              "sampled that one did), "
              f"{job['reference_iterations_per_frame']:.2f} reference iterations per frame"
              + (f" ({no_repairs['reference_iterations_per_frame']:.2f} without repairs)"
                 if name == "hard" and no_repairs else "") + "\n")
        print(table(job, threads, name == "hard", no_repairs if name == "hard" else None))
    print("\ndecode, points per CPU second (per wall second), fraction of one thread's memcpy per "
          "CPU second\n")
    print(decode_table(decode))
    print("\ngoals\n")
    print(goals(jobs, no_repairs, decode))


if __name__ == "__main__":
    main()
