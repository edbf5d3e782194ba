#!/usr/bin/env bash
# Installs what is missing, builds into build/, then runs the main job: the distributed rig
# (recorder + reference_generator + sensor_acquisition + controller + amplifier_output +
# plant_simulator) in lockstep over Cyclone DDS on loopback only (domain 42, discovery tag
# rig-<pid>), on the paper's Fig. 8 ramps with IDA-PBC + IA (deploy/services/rig_lockstep.json).
# It prints progress, exports the recording and prints the tracking metrics computed from it:
#   results/rig_fig8.db (recording), results/rig_fig8.csv (+ .meta.json), results/rig_fig8.logs/
# Non-zero exit, naming the process, if any of them fails. Extra arguments go to `hasel rig`
# (e.g. --duration 3, --config deploy/services/rig_disturbance.json --name rig_fig11).
set -euo pipefail
cd "$(dirname "$0")"
source tools/setup_common.sh
hasel_install_packages
hasel_build
mkdir -p results
./build/tools/hasel/hasel rig --domain 42 --out-dir results --name rig_fig8 "$@"
