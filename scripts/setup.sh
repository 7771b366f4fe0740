#!/usr/bin/env bash
# Installs everything massreach needs to build and test, from Debian's packages only.
set -euo pipefail
packages=(
  build-essential cmake pkg-config clang-format
  libvulkan-dev vulkan-tools mesa-vulkan-drivers vulkan-validationlayers
  glslang-tools libglm-dev catch2 nlohmann-json3-dev libcli11-dev
  assimp-utils assimp-testmodels python3-numpy
  # Real peers and clients the tests and benchmarks check against: the assimp library (an
  # independent BVH reader), Orocos KDL (the IK peer), Blender (BVH import), a one-node Slurm.
  libassimp-dev liborocos-kdl-dev blender slurm-wlm munge
  # Plots and analysis scripts; clang for the libFuzzer targets.
  python3-matplotlib python3-scipy clang libclang-rt-14-dev
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
