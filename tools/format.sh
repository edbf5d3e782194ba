#!/usr/bin/env bash
# Formats the project's own C++ sources with clang-format and the checked-in .clang-format
# (Google base, 100 columns): common/, services/, tools/, tests/, idl/ (*.cpp, *.hpp, *.h).
#   tools/format.sh            rewrite the files in place
#   tools/format.sh --check    change nothing; exit 1 listing the files that are not formatted
# Needs the Debian package clang-format (clang-format 14 on bookworm).
set -euo pipefail
cd "$(dirname "$0")/.."
fmt=$(command -v clang-format-14 || command -v clang-format || true)
[ -n "$fmt" ] || { echo "format.sh: clang-format not found (apt-get install clang-format)" >&2; exit 2; }
git rev-parse --is-inside-work-tree >/dev/null 2>&1 ||
  { echo "format.sh: not a git checkout (the files are listed with git ls-files)" >&2; exit 2; }
mapfile -t files < <(git ls-files 'common/*' 'services/*' 'tools/*' 'tests/*' 'idl/*' | grep -E '\.(cpp|hpp|h)$')
if [ "${1:-}" = "--check" ]; then
  bad=0
  for f in "${files[@]}"; do
    if ! "$fmt" --style=file "$f" | cmp -s - "$f"; then echo "not formatted: $f"; bad=1; fi
  done
  exit $bad
fi
"$fmt" --style=file -i "${files[@]}"
