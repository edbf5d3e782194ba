#!/usr/bin/env bash
# Installs what is missing, builds into build/, runs the whole ctest suite.
# Exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")"
source tools/setup_common.sh
hasel_install_packages
hasel_build -DHASEL_WERROR=ON  # CI: a compiler warning in the project's code fails the build
jobs=$(nproc 2>/dev/null || echo 2)
cd build
ctest --output-on-failure -j "$jobs" --timeout 600 "$@"
