// controller service: hasel/eng/reference (latched) + hasel/eng/measurement (trigger) ->
// hasel/eng/voltage_command + hasel/eng/controller_status (IDA-PBC, paper eq. 23 + IA).
// lockstep: measurement k is processed with the reference of the same sample time.
// realtime: latest reference; latency = now - AdcFrame time of the measurement (end to end).
// Many actuators (`actuators` / `actuator_count`): one ControllerServiceNode per actuator,
// samples routed by actuator_id; lockstep: one CycleDone k per process once every actuator's
// command k is out.
#include "controller_dds.hpp"
#include "hasel/service/run_main.hpp"

int main(int argc, char** argv) {
  return hasel::service::serve(argc, argv, "controller", hasel::services::kControllerDescription,
                               hasel::services::run_controller);
}
