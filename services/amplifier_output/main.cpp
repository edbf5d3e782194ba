// amplifier_output service: hasel/eng/voltage_command -> hasel/dev/dac_command, with limits,
// slew limit, stale/non-finite rejection, watchdog, latched e-stop (hasel/sys/estop or
// SIGUSR1) and lifecycle; status on hasel/eng/amplifier_status.
// lockstep: one DacCommand per VoltageCommand (+ CycleDone). realtime: one per command, and one
// per period when no command came (so the watchdog ramp reaches the DAC).
//
// Device backend (`amplifier_output.device`):
//   dds  the DacCommand on hasel/dev/dac_command (deployment partition) is the output;
//   iio  the DAC code goes to Linux IIO sysfs (`iio.dac`, out_voltageN_raw, common/iio) first,
//        then the DacCommand (with the quantised volts actually written) is published as a
//        mirror for the recorder and a shadow twin; 0 V is written at exit in either mode.
// Many actuators (`actuators` / `actuator_count`, `dds` backend only): one node per actuator
// (own limits state, watchdog, lifecycle), commands routed by actuator_id; an EStop for one
// actuator stops that node, ALL_ACTUATORS or SIGUSR1 stops every node; lockstep: one
// CycleDone k per process once every actuator's DacCommand k is out.
#include "amplifier_output_dds.hpp"
#include "hasel/service/run_main.hpp"

int main(int argc, char** argv) {
  return hasel::service::serve(argc, argv, "amplifier_output",
                               hasel::services::kAmplifierOutputDescription,
                               hasel::services::run_amplifier_output);
}
