#!/usr/bin/env bash
# Checks that two builds of massreach (say main's and a kernel change's) write the same bytes:
# `retarget --ik --backend vulkan` on eight jobs (friendly targets, targets all around the
# shoulder under object-shoulder, orientation-aware, an elbow hint, small chunks, and mixes), the
# take cut into its reaches, and `cmp` of every .npy each writes. Exit 0 when all are identical,
# 1 when a file differs or a job fails.
# Usage: same-outputs.sh MASSREACH_A MASSREACH_B [DIR] (a temporary directory by default)
set -uo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 MASSREACH_A MASSREACH_B [DIR]" >&2
  exit 2
fi
a="$1" b="$2" dir="${3:-$(mktemp -d)}"
for bin in "$a" "$b"; do
  [ -x "$bin" ] || { echo "$0: $bin: not an executable" >&2; exit 2; }
done
mkdir -p "$dir"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
take=/usr/share/assimp/models/BVH/Boxing_Toes.bvh  # Debian's assimp-testmodels (setup.sh)
"$a" targets --samples 60 --actor-grid 2,1 --reach 0.3:0.9 --orientation random --seed 3 \
  --out "$dir/friendly.json" >/dev/null || exit 1
"$a" targets --samples 60 --actor-grid 2,1 --reach 0.0:1.2 --sector 360 --elevation -90:90 \
  --orientation random --seed 4 --out "$dir/around.json" >/dev/null || exit 1
jobs=(
  "friendly|--targets $dir/friendly.json"
  "hard|--targets $dir/around.json --frame object-shoulder"
  "orientation|--targets $dir/friendly.json --orientation-weight 0.3"
  "elbow|--targets $dir/friendly.json --elbow down"
  "chunks|--targets $dir/friendly.json --chunk-points 1001"
  "hard-orientation|--targets $dir/around.json --frame object-shoulder --orientation-weight 0.3"
  "hard-elbow-chunks|--targets $dir/around.json --frame object-shoulder --elbow out --chunk-points 1001"
  "mixed|--targets $dir/around.json --orientation-weight 0.3 --elbow down --chunk-points 1001"
)
status=0
for job in "${jobs[@]}"; do
  name=${job%%|*}
  read -r -a args <<<"${job#*|}"
  for side in a b; do
    bin=$a
    [ "$side" = b ] && bin=$b
    rm -rf "${dir:?}/$side-$name"
    if ! "$bin" retarget --demos "$take" --demos-units cm "${args[@]}" --ik --backend vulkan \
      --out "$dir/$side-$name" >"$dir/$side-$name.log" 2>&1; then
      echo "$name: $bin failed (see $dir/$side-$name.log)"
      status=1
    fi
  done
  files=0 differ=0
  for f in "$dir/a-$name"/*.npy; do
    [ -e "$f" ] || continue
    files=$((files + 1))
    if ! cmp -s "$f" "$dir/b-$name/$(basename "$f")"; then
      differ=$((differ + 1))
      echo "  $name: $(basename "$f") differs"
    fi
  done
  echo "$name: $files .npy files, $differ differ"
  [ "$files" -gt 0 ] && [ "$differ" -eq 0 ] || status=1
done
exit $status
