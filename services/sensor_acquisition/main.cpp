// sensor_acquisition service: ADC frames -> hasel/eng/measurement (calibration,
// dropout/outlier/saturation flags, state estimator). Also reads hasel/eng/voltage_command
// (the estimator's prediction input). lockstep: frame k is processed once the command of tick
// k-1 is in (CycleDone per frame).
//
// Device backend (`sensor_acquisition.device`):
//   dds  frames from hasel/dev/adc_frame in the deployment partition (plant simulator or any
//        DAQ bridge);
//   iio  frames read from Linux IIO sysfs (`iio.adc`, common/iio) and mirrored on
//        hasel/dev/adc_frame (partition) for the recorder and a shadow twin. Trigger: lockstep:
//        ClockTick k of the emulating plant simulator (it has written frame k to the files);
//        realtime: the service's own period timer.
// Many actuators (`actuators` / `actuator_count`, `dds` backend only): one node per actuator,
// frames and commands routed by actuator_id; lockstep: one CycleDone k per process once every
// actuator's Measurement k is out.
#include "hasel/service/run_main.hpp"
#include "sensor_acquisition_dds.hpp"

int main(int argc, char** argv) {
  return hasel::service::serve(argc, argv, "sensor_acquisition",
                               hasel::services::kSensorAcquisitionDescription,
                               hasel::services::run_sensor_acquisition);
}
