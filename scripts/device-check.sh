#!/usr/bin/env bash
# The checks to run when a session is lent a GPU machine (the `device` tool), prepared so that one
# call does them all inside its few minutes. That machine's image is built for CUDA, has no
# package registry and may have no Vulkan loader, so the binaries and Debian's libraries travel
# with the working tree:
#
#   bash scripts/device-check.sh pack       # here, after the Release build: fills .device/
#   bash scripts/device-check.sh run OUT    # there, in the repo root, with .device carried
#
# `pack` copies massreach, bench_ik, bench_retarget and massreach_tests from build/ and downloads
# libvulkan1 and the tests' libraries (assimp's) with apt-get into .device/ (ignored by git).
# `run` unpacks those libraries under /tmp (never over /), finds the NVIDIA Vulkan driver (the
# loader's own search, else the driver's folder under /usr/local/nvidia), and then, each step
# under its own timeout so that one hang cannot eat the call:
#   1. the machine: GPU, driver, kernel, cores, glibc;
#   2. `massreach devices`: whether the driver exposes Vulkan at all (the run stops here if not);
#   3. the GPU tests (`massreach_tests "[gpu]"`): the GPU against the CPU reference on this device;
#   4. bench_ik at 3000 clips with device-local and with host-visible buffers (Vulkan and the CPU
#      reference on all threads) and at 12000 clips (Vulkan, device-local): the occupancy limit;
#   5. bench_retarget at 10^7 and 10^8 points, both buffer kinds, with the CPU reference.
# It writes OUT/summary.txt (also printed: the device tool's reply shows it) and
# OUT/device-check.tar.gz with every log and JSON. Five minutes or so; give the call 540 s.
set -uo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
pack="$here/.device"

case "${1:-}" in
pack)
  build="$here/build"
  for b in massreach bench/bench_ik bench/bench_retarget tests/massreach_tests; do
    [[ -x "$build/$b" ]] || { echo "device-check: $build/$b not built (Release build first)" >&2; exit 1; }
  done
  rm -rf "$pack" && mkdir -p "$pack/debs"
  cp "$build/massreach" "$build/bench/bench_ik" "$build/bench/bench_retarget" \
    "$build/tests/massreach_tests" "$pack/"
  # The tests find the CLI and the scripts at this checkout's paths, compiled in.
  echo "$here" >"$pack/source-dir"
  # apt-get download writes into the working directory; names as the device tool wants them
  # (letters, digits, '.', '_', '-').
  (cd "$pack/debs" && apt-get download -q libvulkan1 libassimp5 libdraco7 libminizip1) ||
    { echo "device-check: apt-get download failed" >&2; exit 1; }
  for f in "$pack"/debs/*.deb; do
    plain="$pack/debs/$(basename "$f" | tr -c 'A-Za-z0-9._\n-' '_')"
    [[ "$f" == "$plain" ]] || mv "$f" "$plain"
  done
  du -sh "$pack"
  echo "device-check: packed; run there: bash scripts/device-check.sh run \"\$OUT\" (carry .device)"
  exit 0
  ;;
run) ;;
*)
  echo "usage: scripts/device-check.sh pack | run OUT" >&2
  exit 2
  ;;
esac

out="${2:?usage: scripts/device-check.sh run OUT}"
[[ -x "$pack/massreach" ]] || { echo "device-check: no $pack/massreach: pack it here and carry .device" >&2; exit 1; }
mkdir -p "$out"
work=/tmp/massreach-device-check
rm -rf "$work" && mkdir -p "$work/root" "$work/logs"
summary="$out/summary.txt"
: >"$summary"
say() { echo "$*" | tee -a "$summary"; }
# Runs "$@" under a timeout, its output in logs/NAME; says how it ended.
step() {
  local name=$1 limit=$2
  shift 2
  local start=$SECONDS
  timeout "$limit" "$@" >"$work/logs/$name" 2>"$work/logs/$name.err"
  local rc=$?
  say "$name: exit $rc in $((SECONDS - start)) s$([[ $rc == 124 ]] && echo " (timed out at $limit s)")"
  return $rc
}
finish() {
  tar -czf "$out/device-check.tar.gz" -C "$work" logs
  exit 0
}

say "== machine"
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>&1 || echo "no nvidia-smi"; } |
  tee -a "$summary"
say "kernel $(uname -r), $(nproc) cores, $(ldd --version 2>&1 | head -1)"

for f in "$pack"/debs/*.deb; do dpkg-deb -x "$f" "$work/root"; done
export LD_LIBRARY_PATH="$work/root/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# The driver's manifest names its library (libGLX_nvidia.so.0) for the loader to find by name.
for d in /usr/local/nvidia/lib64 /usr/local/nvidia/lib; do
  [[ -d "$d" && ":$LD_LIBRARY_PATH:" != *":$d:"* ]] && LD_LIBRARY_PATH="$LD_LIBRARY_PATH:$d"
done
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$work/xdg}
mkdir -p "$XDG_RUNTIME_DIR"
if ! ls /usr/share/vulkan/icd.d/*nvidia* /etc/vulkan/icd.d/*nvidia* >/dev/null 2>&1; then
  for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json \
    $(find /usr/local/nvidia /usr/share /etc -name 'nvidia_icd*.json' 2>/dev/null); do
    if [[ -f "$icd" ]]; then
      export VK_DRIVER_FILES="$icd"
      break
    fi
  done
fi
say "Vulkan driver manifest: ${VK_DRIVER_FILES:-found by the loader}"

say "== devices"
if ! step devices 60 "$pack/massreach" devices; then
  say "massreach devices failed: the driver exposes no usable Vulkan device here"
  tail -5 "$work/logs/devices.err" | tee -a "$summary"
  # What the loader tried, for the note (in the tarball).
  VK_LOADER_DEBUG=all timeout 60 "$pack/massreach" devices >"$work/logs/loader-debug" 2>&1
  ls -lR /usr/local/nvidia /usr/share/vulkan /etc/vulkan >"$work/logs/vulkan-files" 2>&1
  finish
fi
tee -a "$summary" <"$work/logs/devices"
if grep -qi nvidia "$work/logs/devices"; then export MASSREACH_DEVICE=NVIDIA; fi
say "device chosen: ${MASSREACH_DEVICE:-the best ranked}"

say "== GPU tests"
# The tests drive the CLI at build/massreach and read scripts/ under the checkout they were built
# in: that path leads to this copy, and build/massreach (not carried: ignored) to the packed one.
built_in=$(cat "$pack/source-dir")
if [[ "$built_in" != "$here" && ! -e "$built_in" ]]; then
  mkdir -p "$(dirname "$built_in")" && ln -s "$here" "$built_in"
fi
mkdir -p "$here/build"
[[ -e "$here/build/massreach" ]] || ln -s "$pack/massreach" "$here/build/massreach"
step gpu-tests 240 "$pack/massreach_tests" "[gpu]"
grep -E "^(All tests passed|test cases:)" "$work/logs/gpu-tests" | tee -a "$summary"

say "== bench_ik"
for buffers in device-local host-visible; do
  MASSREACH_VULKAN_BUFFERS=$buffers step "ik-3000-$buffers.json" 150 "$pack/bench_ik" --clips 3000 \
    --repeats 3 --backends vulkan,cpu-all-threads
done
MASSREACH_VULKAN_BUFFERS=device-local step ik-12000-device-local.json 150 "$pack/bench_ik" \
  --clips 12000 --repeats 3 --backends vulkan

say "== bench_retarget"
for buffers in device-local host-visible; do
  MASSREACH_VULKAN_BUFFERS=$buffers step "retarget-$buffers.json" 150 "$pack/bench_retarget" \
    --min-points 10000000 --max-points 100000000 --repeats 3 --backends vulkan,cpu-all-threads
done

say "== figures (medians)"
python3 - "$work/logs" <<'PY' | tee -a "$summary"
import glob, json, os, sys

for path in sorted(glob.glob(os.path.join(sys.argv[1], "*.json"))):
    try:
        report = json.load(open(path))
    except (OSError, ValueError) as e:
        print(f"{os.path.basename(path)}: unreadable ({e})")
        continue
    name = os.path.basename(path)[:-5]
    for job, entry in report.get("jobs", {}).items():
        r = entry["results"]
        v, c = r.get("vulkan", {}), r.get("cpu-all-threads")
        line = (f"{name} {job}: Vulkan {v.get('frame_solves_per_s', 0):.3g} frame-solves/s "
                f"(GPU timestamps {v.get('gpu_frame_solves_per_s', 0):.3g}), "
                f"{v.get('kernel_iterations_per_frame', 0):.2f} iterations a frame")
        if c:
            line += f", {v['frame_solves_per_s'] / c['frame_solves_per_s']:.2f}x the CPU reference"
        if "repairs" in v:
            line += f", repairs {100 * v['repairs']['fraction_of_wall']:.0f}% of the wall time"
        print(line)
    for size in report.get("sizes", []):
        v, c = size.get("vulkan", {}), size.get("cpu-all-threads")
        line = (f"{name} {size['points']} points: Vulkan {v.get('points_per_s', 0):.3g} points/s, "
                f"{100 * v.get('fraction_of_memcpy', 0):.0f}% of memcpy")
        if c:
            line += f", {v['points_per_s'] / c['points_per_s']:.2f}x the CPU reference"
        print(line)
PY
finish
