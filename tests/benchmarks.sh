#!/usr/bin/env bash
# The benchmarks and the README's report scripts as a user runs them, on tiny batches:
#  - every benchmark rejects an unknown option, a repeated one and a bad value (exit 2, naming it);
#  - bench_peers' ratios are the quotients of the rates it measured in the same run, its fractions
#    lie in [0, 1], and massreach meets the goals' accuracy floor on the friendly job (99.9% of
#    reachable frames within 1 mm), and Vulkan's fractions agree with the CPU reference's (within 0.5
#    percentage points), which is the same on one thread and on all;
#  - massreach's and NR_JL's joints stay inside the limits; the limits-reachable frames lie within
#    reach and hold every frame massreach put within 1 mm, and the search finds the sampled frames
#    known to be within the limits;
#  - bench_ik's and bench_peers' hard jobs report repairs that add up, and the --ik-repairs 0 run
#    none;
#  - scripts/bench_tables.py prints the JSON's own figures in its tables and goal lines;
#  - scripts/plot_bench.py writes a PNG.
#
#   tests/benchmarks.sh BENCH_DIR   (the build's bench/; exit 77, skipped, without bench_peers)
set -euo pipefail
bench=$(realpath "$1")
here=$(cd "$(dirname "$0")/.." && pwd)
python=/usr/bin/python3  # Debian's, with python3-matplotlib (scripts/setup.sh)
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
[[ -x "$bench/bench_peers" ]] || { echo "SKIP: no bench_peers (Orocos KDL not installed)"; exit 77; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# A run that must fail with exit 2 and say `expected`.
rejects() {
  local expected=$1
  shift
  local status=0
  "$@" >"$work/out" 2>&1 || status=$?
  if [[ $status != 2 ]] || ! grep -qF -- "$expected" "$work/out"; then
    echo "FAIL: $* exited $status, expected 2 and '$expected':"
    cat "$work/out"
    exit 1
  fi
}
for name_option in bench_ik:--clips bench_retarget:--repeats bench_mass_job:--demos \
  bench_peers:--jobs; do
  name=${name_option%:*} option=${name_option#*:}
  rejects "--clip: unknown option" "$bench/$name" --clip 3
  rejects "$option: needs a value" "$bench/$name" "$option"
done
rejects "--clips: 3x: expected a positive whole number" "$bench/bench_ik" --clips 3x
rejects "--clips: 30,,300: expected a comma-separated list" "$bench/bench_peers" --clips 30,,300
rejects "--jobs: easy: unknown job" "$bench/bench_peers" --jobs easy
rejects "--ik-repairs: given twice" "$bench/bench_peers" --ik-repairs 0 --ik-repairs 1
rejects "more than --max-points" "$bench/bench_retarget" --min-points 1000 --max-points 10
rejects "--backend: gpu: expected vulkan or cpu" "$bench/bench_mass_job" --backend gpu
rejects "--frames: 500: the built-in reaches have at most" "$bench/bench_mass_job" --frames 500

"$bench/bench_peers" --clips 30 --repeats 1 >"$work/peers.json"
"$bench/bench_peers" --clips 30 --repeats 1 --jobs hard --ik-repairs 0 >"$work/no-repairs.json"
"$bench/bench_retarget" --min-points 10000 --max-points 100000 --repeats 1 >"$work/retarget.json"
"$bench/bench_ik" --clips 60 --repeats 1 --backends vulkan >"$work/ik.json"
"$python" "$here/scripts/bench_tables.py" --peers "$work/peers.json" \
  --retarget "$work/retarget.json" --no-repairs "$work/no-repairs.json" --clips 30 >"$work/tables.md"
"$python" "$here/scripts/plot_bench.py" --peers "$work/peers.json" \
  --retarget "$work/retarget.json" --rate cpu --out "$work/bench.png"

"$python" - "$work" <<'PY'
import json
import re
import sys

work = sys.argv[1]
peers = json.load(open(f"{work}/peers.json"))
no_repairs = json.load(open(f"{work}/no-repairs.json"))
decode = json.load(open(f"{work}/retarget.json"))
ik = json.load(open(f"{work}/ik.json"))
tables = open(f"{work}/tables.md").read()
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)


def close(a, b, rel):
    return abs(a - b) <= rel * abs(b)


for report in (peers, no_repairs):
    for job, entry in report["jobs"].items():
        for size in entry["sizes"]:
            solvers = size["solvers"]
            kdl = solvers["kdl-lma-1-thread"]
            for name, s in solvers.items():
                at = f"{job} {size['clips']} clips {name}"
                check(close(s["ratio_to_kdl_lma_1_thread"],
                            s["frame_solves_per_s"] / kdl["frame_solves_per_s"], 1e-9),
                      f"{at}: ratio to KDL is not the quotient of the rates")
                check(close(s["cpu_time_ratio_to_kdl_lma_1_thread"],
                            s["frame_solves_per_cpu_s"] / kdl["frame_solves_per_cpu_s"], 1e-9),
                      f"{at}: CPU-time ratio to KDL is not the quotient of the rates")
                for key, value in s.items():
                    if key.startswith(("fraction_", "reachable_fraction_",
                                       "limits_reachable_fraction_")):
                        check(0.0 <= value <= 1.0, f"{at}: {key} = {value}")
            # massreach's joints hold the limits, so each of its frames within 1 mm is
            # limits-reachable: the two fractions count the same frames.
            at = f"{job} {size['clips']} clips"
            search = size["limits_reachable_search"]
            check(size["limits_reachable_frames"] <= size["reachable_frames"],
                  f"{at}: more limits-reachable frames than reachable ones")
            check(search["frames_found"] <= search["frames_searched"], f"{at}: search counts")
            check(search["witnessed_frames_sampled"] > 0 and
                  search["witnessed_frames_found"] >= 0.99 * search["witnessed_frames_sampled"],
                  f"{at}: the search misses frames known to be within the limits")
            for name in ("vulkan", "cpu-1-thread", "cpu-all-threads", "kdl-nr-jl-1-thread"):
                check(solvers[name]["fraction_within_limits"] == 1.0,
                      f"{at} {name}: joints outside the limits")
            for name in ("vulkan", "cpu-1-thread", "cpu-all-threads"):
                s = solvers[name]
                check(abs(s["limits_reachable_fraction_within_1mm"] * size["limits_reachable_frames"]
                          - s["reachable_fraction_within_1mm"] * size["reachable_frames"]) < 0.5,
                      f"{at} {name}: its frames within 1 mm are not all limits-reachable")
            # The CPU reference gives the same fractions on one thread and on all, and Vulkan's
            # (float) agree with them within 0.5 percentage points: at these 30 clips a few frames
            # of the hard job can differ (4 of 3990 without repairs at f6eb046, none at de9768b),
            # at the README's 3000 clips under 0.03 points.
            reference = solvers["cpu-1-thread"]
            for key, value in reference.items():
                if not key.startswith(("fraction_", "reachable_fraction_",
                                       "limits_reachable_fraction_")) or "peak" in key:
                    continue
                check(solvers["cpu-all-threads"][key] == value,
                      f"{at}: the CPU reference's {key} differs between 1 thread and all")
                check(abs(solvers["vulkan"][key] - value) <= 0.005,
                      f"{at}: Vulkan's {key} {solvers['vulkan'][key]} against the CPU's {value}")
            if job == "friendly":
                for name in ("vulkan", "cpu-1-thread", "cpu-all-threads"):
                    check(solvers[name]["reachable_fraction_within_1mm"] >= 0.999,
                          f"friendly {name}: under 99.9% of reachable frames within 1 mm")
check(bool(peers["devices"].get("vulkan")), "no Vulkan device named")

# Every row of bench_tables.py's IK tables shows its solver's rates from the JSON (3 significant
# digits), and the goal lines its ratios to KDL.
LABELS = {"massreach Vulkan (lavapipe)": "vulkan",
          "massreach CPU reference, 1 thread": "cpu-1-thread",
          f"massreach CPU reference, {peers['threads']} threads": "cpu-all-threads",
          "KDL LMA, 1 thread (no limits)": "kdl-lma-1-thread",
          f"KDL LMA, {peers['threads']} threads (no limits)": "kdl-lma-all-threads",
          "KDL NR_JL, 1 thread": "kdl-nr-jl-1-thread",
          f"KDL NR_JL, {peers['threads']} threads": "kdl-nr-jl-all-threads"}
sections = re.split(r"\n(?=friendly: |hard: |decode, )", tables)
rows_seen = 0
for section in sections:
    job = section.split(":")[0]
    if job not in ("friendly", "hard"):
        continue
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        label = cells[0]
        source = peers["jobs"][job]["sizes"][0]["solvers"]
        if label.endswith(", `--ik-repairs 0`"):
            label = label[: -len(", `--ik-repairs 0`")]
            source = no_repairs["jobs"]["hard"]["sizes"][0]["solvers"]
        if label not in LABELS:
            continue
        s = source[LABELS[label]]
        rows_seen += 1
        check(close(float(cells[1]), s["frame_solves_per_s"], 0.006),
              f"{job} table, {cells[0]}: wall rate {cells[1]} against {s['frame_solves_per_s']}")
        check(close(float(cells[2]), s["frame_solves_per_cpu_s"], 0.006),
              f"{job} table, {cells[0]}: CPU rate {cells[2]} against {s['frame_solves_per_cpu_s']}")
check(rows_seen == 7 + 7 + 3, f"{rows_seen} solver rows in the IK tables, expected 17")
for job in ("friendly", "hard"):
    v = peers["jobs"][job]["sizes"][0]["solvers"]["vulkan"]
    found = re.search(rf"^{job}: ([0-9.]+)x KDL LMA 1 thread", tables, re.M)
    check(found is not None and
          abs(float(found.group(1)) - v["ratio_to_kdl_lma_1_thread"]) <= 0.051,
          f"{job} goal line does not show Vulkan's ratio to KDL (one decimal)")
decode_rows = [l for l in tables.split("decode, ")[1].splitlines() if l.startswith("| 10^")]
check(len(decode_rows) == len(decode["sizes"]), "the decode table has a row per batch size")

# The repairs (VulkanBackend::last_repair_profile, bench::repairs_json): reported on the hard job,
# whose clips miss frames, by bench_ik and bench_peers, as a part of its kernel iterations and wall
# time; absent where the repairs are off.
def check_repairs(at, vk, frames):
    r = vk.get("repairs")
    check(r is not None, f"{at}: no repairs reported")
    if r is None:
        return
    # Every clip under repair solves an anchor or rules one out (the reach map), and the hard
    # job's targets beyond the limits' reach give the map some to rule out.
    check(r["anchors"] + r["anchors_ruled_out"] >= r["clips"] > 0,
          f"{at}: {r['anchors']} anchors and {r['anchors_ruled_out']} ruled out, {r['clips']} clips")
    check(r["anchors_ruled_out"] > 0, f"{at}: the reach map ruled out no anchor")
    check(r["splices_kept"] <= r["anchors_converged"] <= r["anchors"],
          f"{at}: {r['splices_kept']} kept of {r['anchors_converged']} converged anchors")
    check(close(r["fraction_of_kernel_iterations"],
                r["iterations"] / (vk["kernel_iterations_per_frame"] * frames), 1e-9),
          f"{at}: fraction_of_kernel_iterations is not the quotient of the iterations")
    for key in ("fraction_of_kernel_iterations", "fraction_of_wall"):
        check(0.0 < r[key] < 1.0, f"{at}: {key} = {r[key]}")
    check(0.0 < r["gpu_seconds"] <= r["seconds"],
          f"{at}: {r['gpu_seconds']} s on the GPU of {r['seconds']} s")


hard = ik["jobs"]["hard"]
check_repairs("bench_ik hard", hard["results"]["vulkan"], hard["frames"])
peers_hard = peers["jobs"]["hard"]["sizes"][0]
check_repairs("bench_peers hard", peers_hard["solvers"]["vulkan"], peers_hard["frames"])
check("repairs" not in no_repairs["jobs"]["hard"]["sizes"][0]["solvers"]["vulkan"],
      "bench_peers --ik-repairs 0 reports repairs")
# The hard goal line shows the repairs' share of the wall time (whole percent).
found = re.search(r"^hard: .*; repairs ([0-9]+)% of the wall time", tables, re.M)
share = peers_hard["solvers"]["vulkan"].get("repairs", {}).get("fraction_of_wall")
check(found is not None and share is not None and abs(int(found.group(1)) - 100 * share) <= 0.51,
      "the hard goal line does not show the repairs' share of the wall time")
# ... and how many anchors the reach map ruled out, of all it considered.
found = re.search(r"^hard: .*, ([0-9]+) of ([0-9]+) anchors ruled out by the reach map", tables, re.M)
r = peers_hard["solvers"]["vulkan"].get("repairs", {})
check(found is not None and r and int(found.group(1)) == r["anchors_ruled_out"] and
      int(found.group(2)) == r["anchors"] + r["anchors_ruled_out"],
      "the hard goal line does not show the anchors the reach map ruled out")

png = open(f"{work}/bench.png", "rb").read(8)
check(png == b"\x89PNG\r\n\x1a\n", "plot_bench.py wrote no PNG")
if failures:
    print("FAIL:\n  " + "\n  ".join(failures))
    print(tables)
    sys.exit(1)
print(f"benchmarks: options checked, {rows_seen} table rows match their JSON, the repairs add up, "
      "plot written")
PY
