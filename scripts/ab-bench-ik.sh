#!/usr/bin/env bash
# Compares two builds of bench_ik (say main's and a kernel change's) on this machine: runs them
# alternately, PAIRS times each, and prints per job the median of the pairs' ratios B/A in
# frame-solves per wall second and per CPU second, with every pair's ratio. Single runs of one
# binary spread by 10-40% on a shared 2-core machine; pairs run back to back see the same load, so
# their ratios compare, and an A/A run (the same binary twice) shows the noise to read them against.
# Usage: ab-bench-ik.sh BENCH_IK_A BENCH_IK_B [PAIRS] (3 by default)
# Environment: CLIPS (4000), REPEATS (5), OUT (a directory that keeps the JSON; a temporary one
# otherwise).
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 BENCH_IK_A BENCH_IK_B [PAIRS]" >&2
  exit 2
fi
a="$1" b="$2" pairs="${3:-3}"
for bin in "$a" "$b"; do
  [ -x "$bin" ] || { echo "$0: $bin: not an executable" >&2; exit 2; }
done
out="${OUT:-$(mktemp -d)}"
mkdir -p "$out"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
for i in $(seq 1 "$pairs"); do
  for side in a b; do
    bin=$a
    [ "$side" = b ] && bin=$b
    "$bin" --clips "${CLIPS:-4000}" --repeats "${REPEATS:-5}" --backends vulkan >"$out/$side$i.json"
  done
done
/usr/bin/python3 - "$out" "$pairs" <<'PY'
import json
import statistics
import sys

out, pairs = sys.argv[1], int(sys.argv[2])
runs = {side: [json.load(open(f"{out}/{side}{i}.json")) for i in range(1, pairs + 1)]
        for side in "ab"}
device = runs["a"][0]["jobs"]["friendly"]["results"]["vulkan"]["device"]
print(f"bench_ik B/A, {pairs} alternating pairs on {device}")
for key, label in [("frame_solves_per_s", "per wall second"),
                   ("frame_solves_per_cpu_s", "per CPU second")]:
    print(label)
    for job in runs["a"][0]["jobs"]:
        rate = lambda run: run["jobs"][job]["results"]["vulkan"][key]
        ratios = [rate(b) / rate(a) for a, b in zip(runs["a"], runs["b"])]
        pairs_text = " ".join(f"{r:.2f}" for r in ratios)
        print(f"  {job:22s} median {statistics.median(ratios):.3f}  pairs {pairs_text}  "
              f"A {statistics.median(map(rate, runs['a'])):.3g}  "
              f"B {statistics.median(map(rate, runs['b'])):.3g}")
PY
