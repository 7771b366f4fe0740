#!/usr/bin/env bash
# Installs what massreach needs, builds it, and runs the main job on the built-in default data:
# the shipped demonstrations retargeted to the default targets on the Vulkan device, checked
# against the CPU reference. Results go to ./massreach-out (or the directory given as $1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
build/massreach retarget --ik --verify --out "${1:-massreach-out}"
