#!/usr/bin/env bash
# Installs what massreach needs, builds it with warnings as errors, checks formatting, and runs
# every test (CPU reference tests and Vulkan tests on whatever device is present: lavapipe in CI).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DMASSREACH_WERROR=ON
cmake --build build -j"$(nproc)"
bash scripts/check-format.sh
cd build && ctest --output-on-failure -j1
