#!/usr/bin/env bash
# Installs what massreach needs, builds it with warnings as errors, checks formatting, and runs
# every test (CPU reference tests and Vulkan tests on whatever device is present: lavapipe in CI,
# with the validation layer and synchronization validation on), then the whole suite again in an
# AddressSanitizer + UndefinedBehaviorSanitizer build (build-sanitize/), and a bounded fuzzing run
# of every input reader (scripts/fuzz.sh, build-fuzz/; MASSREACH_FUZZ_SECONDS per reader). Each
# step prints how long it took. MASSREACH_CI_SANITIZE=0 skips the sanitizer and fuzzing steps
# (for a quick local run; CI runs them).
set -euo pipefail
cd "$(dirname "$0")/.."
step() {
  local name="$1" start=$SECONDS
  shift
  "$@"
  echo "ci: $name: $((SECONDS - start)) s"
}
build() {
  cmake -S . -B "$1" -DCMAKE_BUILD_TYPE=Release -DMASSREACH_WERROR=ON "${@:2}"
  cmake --build "$1" -j"$(nproc)"
}
run_tests() { (cd "$1" && ctest --output-on-failure -j1); }
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
step "build" build build
step "format" bash scripts/check-format.sh
step "tests" run_tests build
if [ "${MASSREACH_CI_SANITIZE:-1}" != 0 ]; then
  # Every leak fails (nothing is suppressed; the suite runs without the validation layer here, see
  # tests/CMakeLists.txt, and the sanitized build keeps the Vulkan drivers loaded to the end, see
  # host/vk/context.cpp, since one of lavapipe's allocations shows as leaked once it is unloaded);
  # UBSan findings stop the test that hit them.
  export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0"
  export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
  step "sanitizer build" build build-sanitize -DMASSREACH_SANITIZE=ON -DMASSREACH_BENCH=OFF
  step "sanitizer tests" run_tests build-sanitize
  unset ASAN_OPTIONS UBSAN_OPTIONS
  step "fuzz" bash scripts/fuzz.sh "${MASSREACH_FUZZ_SECONDS:-20}"
fi
