// Plant simulator node (no DDS): DacCommand (latched) -> amplifier model -> the port-Hamiltonian
// model integrated by sim::Simulator (Rodas4 by default, with sim::plant_tick_options: ~5 us
// per tick, ~20x below CVODE at rtol 1e-6, the simulator's default tolerances with effects;
// CVODE on request, PlantSimulatorConfig::integrator) -> sensor signals with seeded
// noise -> ADC quantisation -> AdcFrame; plus SimTruth and the scenario's load changes (LoadEvent).
//
// Per step(k, t_k):  input over [t_{k-1}, t_k] = amplifier drive of the DAC command latched at
// t_{k-1} (control::AmplifierModel: gain, [v_min, v_max], current limit i_max = slew i_max/C(q));
// load changes with t <= t_k applied at their time; then the state at t_k is sampled:
//   laser_V   = adc(q_meas / laser_m_per_V + laser_offset_V)
//   current_V = adc(i_meas / current_A_per_V + current_offset_V)   (i averaged over the period)
//   voltage_V = adc(v_meas / voltage_V_per_V + voltage_offset_V)
// where *_meas come from control::SensorAcquisition (Gaussian noise, quantisation, offset; the
// same generator as the in-process runner, so a seed gives the same noise sequence) and adc()
// quantises to adc_bits over [-adc_range_V, +adc_range_V] and clips at the rails.
// The amplifier's bandwidth is represented by its current limit (the slew of a capacitive
// load): the same model as run_closed_loop, so both runners can be compared.
// DAC deadline (the rig's hardware watchdog, see docs/safety.md): when no DacCommand was
// latched during the last dac_deadline_periods steps, the DAC input falls back to 0 V (counted in
// dac_deadline_trips()) until a DacCommand comes again. The amplifier service publishes one
// DacCommand per period in real time, so its death or stall reaches 0 V here however it happens; in
// lockstep every tick carries one.
#pragma once

#include <cstdint>
#include <vector>

#include "hasel/control/closed_loop.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/service/calibration.hpp"

namespace hasel::services {

using Calibration = service::Calibration;

struct LaserDropout {
  double t_s = 0, duration_s = 0;  ///< the laser reads out of range (its rail) meanwhile
};

struct PlantSimulatorConfig {
  uint32_t actuator_id = 0;
  control::PlantConfig plant;
  control::SensorConfig sensors;
  control::AmplifierConfig amplifier;
  Calibration hardware;  ///< the sensors' true scale factors (sensor_acquisition calibrates)
  int adc_bits = 16;
  double adc_range_V = 10.0;
  double start_m = 0.0;
  int64_t period_ns = 1000000;
  std::vector<LaserDropout> laser_dropouts;  ///< fault injection
  int dac_deadline_periods = 4;              ///< 0: off (the DAC holds its last value)
  /// The plant's integrator: Rodas4 (one-step, no restart cost at the period's input kink;
  /// within 0.3 um and 2 uA of the CVODE rtol 1e-8 reference, tests/sim test_sim_tick), or
  /// CVODE at plant.rtol (BDF order <= 3), the reference.
  sim::Integrator integrator = sim::Integrator::kRodas4;
};

class PlantSimulatorNode {
 public:
  explicit PlantSimulatorNode(const PlantSimulatorConfig& cfg);

  /// Latched: the DAC volts applied from the next step on (the deadline counts from it).
  void on_dac(const msg::DacCommand& d);
  /// Adds a load change (absolute mass) at t_s (before scaling), e.g. from a LoadEvent.
  void add_load_change(double t_s, double mass_kg);

  struct Output {
    msg::AdcFrame adc;
    msg::SimTruth truth;
    std::vector<msg::LoadEvent> load_events;  ///< applied during this step
  };
  /// Advances to t_k = tick * period and samples. stamp_ns: sample_time_ns of the outputs
  /// (sim time in lockstep, CLOCK_REALTIME in real time). Throws sim::SimulatorError.
  Output step(uint64_t tick, int64_t stamp_ns);

  double adc(double v) const;
  const sim::Simulator& simulator() const { return sim_; }
  double dac_V() const { return dac_V_; }
  uint64_t dac_deadline_trips() const { return dac_trips_; }

 private:
  PlantSimulatorConfig cfg_;
  sim::Simulator sim_;
  control::SensorAcquisition sensors_;
  control::AmplifierModel amp_;
  std::vector<sim::LoadChange> loads_;
  size_t next_load_ = 0;
  double dac_V_ = 0, Q_prev_ = 0, q_prev_ = 0;
  int64_t dac_src_ns_ = 0;
  uint64_t dac_tick_ = 0, dac_trips_ = 0;
  bool fresh_dac_ = false, have_dac_ = false, dac_expired_ = false;
  bool started_ = false;
  uint64_t seq_ = 0, load_seq_ = 0;
  double t_prev_ = 0;
};

}  // namespace hasel::services
