#!/usr/bin/env bash
# Installs what is missing, builds into build/, then runs the main job on built-in defaults:
# an open-loop simulation of the default rig (5 kV step with a 200 g load, then a 0.2 Hz sine),
# printing a summary and writing results/open_loop.csv (+ .meta.json).
set -euo pipefail
cd "$(dirname "$0")"
source tools/setup_common.sh
hasel_install_packages
hasel_build
mkdir -p results
./build/tools/hasel/hasel open-loop-demo --out results/open_loop.csv "$@"
