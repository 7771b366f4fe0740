#!/usr/bin/env bash
# The main job's two commands (scripts/main-job.sh runs them after setup and build): `massreach
# targets` generates object positions within reach of a 4 x 4 crowd of the built-in human (SAMPLES
# per actor, 250 unless given; random orientations, seeded); `massreach retarget` cuts the
# motion-capture take Boxing_Toes.bvh (Debian's assimp-testmodels, centimetres) into its reaches
# and replays every one against all of them on the Vulkan device, solves the arm's IK, writes the
# bank (arrays, per-clip columns, a few BVH clips), checks a sample against the CPU reference
# (exit 4 when it fails), and prints progress and a summary. Results go to OUT, the targets beside
# it (OUT-targets.json). tests/test_main_job.cpp runs this with a few samples.
# Usage: crowd-bank.sh MASSREACH OUT [SAMPLES]
set -euo pipefail
massreach="$1"
out="${2%/}"
samples="${3:-250}"
"$massreach" targets --samples "$samples" --actor-grid 4,4 --actor-spacing 1.5 --reach 0.3:0.9 \
  --sector 120 --elevation -40:50 --orientation random --seed 1 --out "$out-targets.json"
take=/usr/share/assimp/models/BVH/Boxing_Toes.bvh
"$massreach" retarget --demos "$take" --demos-units cm --targets "$out-targets.json" --ik \
  --bvh 8 --verify --out "$out"
