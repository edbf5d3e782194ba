// reference_generator service: the scenario's reference q*(t) on hasel/eng/reference.
// lockstep: one Reference per ClockTick (+ CycleDone); realtime: at rate_Hz on the wall clock,
// t = 0 at the plant simulator's run start (`start_with_plant`, default true: the run start its
// RUNNING heartbeat carries, so a generator restarted mid-run resumes at the run's present time,
// not at the scenario's beginning), or at once (false: a rig on real hardware has no plant
// simulator).
#include "hasel/service/run_main.hpp"
#include "reference_generator_dds.hpp"

int main(int argc, char** argv) {
  return hasel::service::serve(argc, argv, "reference_generator",
                               hasel::services::kReferenceGeneratorDescription,
                               hasel::services::run_reference_generator);
}
