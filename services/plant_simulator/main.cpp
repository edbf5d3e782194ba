// plant_simulator service: hasel/dev/dac_command -> amplifier model -> PH model (CVODE) ->
// hasel/dev/adc_frame, hasel/sim/truth, hasel/eng/load_event. The clock master:
//   lockstep: publishes ClockTick k + AdcFrame k, waits for DacCommand k and CycleDone k from
//             every peer, then advances to t_{k+1} (as fast as the loop allows);
//   realtime: ticks at 1/period_s on the wall clock with the latest DacCommand.
// Ends after the scenario's duration (or duration_s), announcing STOPPING in its heartbeat.
// Many actuators (`actuators` / `actuator_count`, `dds` device only): one node (model, CVODE,
// noise seed + index) per actuator; every tick steps all of them and publishes one AdcFrame and
// SimTruth per actuator (keyed) and one ClockTick; lockstep waits for the DacCommand k of every
// actuator and one CycleDone k per peer process (each peer serves the plant's actuators).
//
// Device I/O (`plant_simulator.device`):
//   dds     DacCommand in / AdcFrame out on the device topics of the deployment partition;
//   iio     plays the rig's hardware on a fake IIO sysfs tree (`iio` section, common/iio):
//           reads the DAC code from out_voltageN_raw, writes the ADC codes to in_voltageN_raw
//           (temp file + rename). lockstep: ADC files of tick k written, then ClockTick k; the
//           DAC file is read once every peer's CycleDone k is in (amplifier_output writes the
//           file before its CycleDone). realtime: at 1/period_s, the latest DAC code;
//   shadow  a twin beside a rig: DacCommand from the partition `shadow_of` (the rig's), its
//           own AdcFrame and SimTruth in this deployment's partition (e.g. "shadow"). It never
//           drives the rig: no ClockTick, no CycleDone, no LoadEvent, and its heartbeat is
//           "plant_simulator-shadow-<actuator>". lockstep: steps to tick k on DacCommand k;
//           realtime: its own timer from the moment the rig's plant is RUNNING.
#include "hasel/service/run_main.hpp"
#include "plant_simulator_dds.hpp"

int main(int argc, char** argv) {
  return hasel::service::serve(argc, argv, "plant_simulator",
                               hasel::services::kPlantSimulatorDescription,
                               hasel::services::run_plant_simulator);
}
