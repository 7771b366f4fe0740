#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, clang, build-fuzz/) and fuzzes each reader for SECONDS
# (default 30), seeded with the real takes (read in place), the seeds in fuzz/seeds/ and the kept
# regressions. A crash, hang, leak or sanitizer report fails the script; the input that caused
# it is left in build-fuzz/findings/ (keep it in fuzz/regressions/READER/ once fixed).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-30}"
cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DMASSREACH_FUZZ=ON -DMASSREACH_TESTS=OFF -DMASSREACH_BENCH=OFF >/dev/null
cmake --build build-fuzz --target fuzzers -j"$(nproc)"
mkdir -p build-fuzz/findings
for reader in bvh demos targets limits; do
  corpus="build-fuzz/corpus/$reader"
  mkdir -p "$corpus"
  # Only the readers with a kept finding have a regressions folder (git keeps no empty folder).
  seeds=()
  if [ -d "fuzz/regressions/$reader" ]; then seeds+=("fuzz/regressions/$reader"); fi
  case "$reader" in
    bvh) seeds+=(/usr/share/assimp/models/BVH) ;;
    *) seeds+=("fuzz/seeds/$reader") ;;
  esac
  echo "fuzz_$reader: ${seconds}s"
  # -timeout: an input that takes over 10 s is a hang; -rss_limit_mb: one that needs 2 GB is a
  # finding too (a reader must not trust a count in the file).
  build-fuzz/fuzz/fuzz_"$reader" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -max_len=65536 -print_final_stats=1 -artifact_prefix="build-fuzz/findings/$reader-" \
    "$corpus" "${seeds[@]}" 2>&1 | grep -v '^#[0-9]' | tail -20
done
