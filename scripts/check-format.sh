#!/usr/bin/env bash
# Fails if any C++ or shader source differs from the repo's .clang-format style.
set -euo pipefail
cd "$(dirname "$0")/.."
mapfile -t files < <(git ls-files '*.cpp' '*.hpp' '*.h' '*.comp' '*.glsl' 2>/dev/null || find include host tests bench shaders -name '*.[ch]pp' -o -name '*.comp' -o -name '*.glsl' -o -name '*.h')
[ ${#files[@]} -eq 0 ] || clang-format --dry-run -Werror "${files[@]}"
echo "format: ${#files[@]} files clean"
