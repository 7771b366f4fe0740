#!/usr/bin/env bash
# Installs what massreach needs, builds it, and runs the main job: a crowd bank of 4,000 targets
# around a 4 x 4 crowd of the built-in human, the reaches of the motion-capture take Boxing_Toes.bvh
# replayed against every one, with IK, BVH clips and a check against the CPU reference
# (scripts/crowd-bank.sh has the commands). Results go to ./massreach-out (or the directory given
# as $1), the targets beside it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
bash scripts/crowd-bank.sh build/massreach "${1:-massreach-out}"
