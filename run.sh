#!/usr/bin/env bash
# Installs what is missing, builds into build/, then runs the main job: the distributed rig
# (recorder + reference_generator + sensor_acquisition + controller + amplifier_output +
# plant_simulator) in lockstep over Cyclone DDS on loopback only (domain 42, discovery tag
# rig-<pid>), on the paper's Fig. 8 ramps with IDA-PBC + IA (deploy/services/rig_lockstep.json).
# It prints progress, exports the recording, prints the tracking metrics computed from it and
# draws the figure, all in a new folder per run (never overwritten; results/latest -> it):
#   results/rig_fig8-YYYYMMDD-HHMMSS/rig_fig8.db   the recording (with its config files, version)
#                                   /rig_fig8.csv  its export (+ .meta.json)
#                                   /rig_fig8.png  the Fig. 8 figure (+ .svg)
#                                   /logs/         one log per process
# Non-zero exit, naming the process, if any of them fails. Extra arguments go to `hasel rig`
# (e.g. --duration 3, --config deploy/services/rig_disturbance.json --name rig_fig11, --no-plot).
set -euo pipefail
cd "$(dirname "$0")"
source tools/setup_common.sh
hasel_install_packages
hasel_build
mkdir -p results
./build/tools/hasel/hasel rig --domain 42 --out-dir results --name rig_fig8 "$@"
