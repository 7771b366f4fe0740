#!/usr/bin/env bash
# Installs what massreach needs, builds it, and runs the main job: a crowd bank. `massreach
# targets` generates object positions within reach of a 4 x 4 crowd of the built-in human (250
# per actor, random orientations, seeded); `massreach retarget` cuts the motion-capture take
# Boxing_Toes.bvh (Debian's assimp-testmodels, centimetres) into its reaches and replays every one
# against all of them on the Vulkan device, solves the arm's IK, writes the bank (arrays, per-clip
# columns, a few BVH clips), checks a sample against the CPU reference, and prints progress and a
# summary. Results go to ./massreach-out (or the directory given as $1), the targets beside it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
out="${1:-massreach-out}"
build/massreach targets --samples 250 --actor-grid 4,4 --actor-spacing 1.5 --reach 0.3:0.9 \
  --sector 120 --elevation -40:50 --orientation random --seed 1 --out "${out%/}-targets.json"
take=/usr/share/assimp/models/BVH/Boxing_Toes.bvh
build/massreach retarget --demos "$take" --demos-units cm --targets "${out%/}-targets.json" --ik \
  --bvh 8 --verify --out "$out"
