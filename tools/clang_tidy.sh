#!/usr/bin/env bash
# Runs clang-tidy (the .clang-tidy profile: bug-finding checks only, warnings are errors) over
# the project's own sources (common/, services/, tools/), using the compile_commands.json of a
# configured build folder. Exits non-zero on any finding.
#   tools/clang_tidy.sh [build-dir] [file-regex]     e.g. tools/clang_tidy.sh build 'common/model/'
# Needs the Debian package clang-tidy (clang-tidy 14 on bookworm). About 5-15 s per file.
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
filter=${2:-}
[ -f "$build/compile_commands.json" ] || { echo "clang_tidy.sh: $build/compile_commands.json missing (configure first)" >&2; exit 2; }
runner=$(command -v run-clang-tidy-14 || command -v run-clang-tidy || true)
[ -n "$runner" ] || { echo "clang_tidy.sh: run-clang-tidy not found (apt-get install clang-tidy)" >&2; exit 2; }
regex="$PWD/(common|services|tools)/${filter}.*\\.cpp\$"
exec "$runner" -quiet -p "$build" -j "$(nproc 2>/dev/null || echo 2)" "$regex"
