// The plant tick (Rodas4 with sim::plant_tick_options, and with the simulator's default
// tolerances) against the CVODE reference at rtol 1e-8:
// the closed loop of a scenario in deploy/ is run with the reference plant (control::
// run_closed_loop), and its command sequence is replayed tick by tick into a Rodas4 simulator
// the way the plant simulator service drives its plant (a new amplifier ramp + hold each
// period, its slew from the plant's own C(q)). At every tick: stroke within 0.3 um (the
// laser's LSB), the terminal current at the tick and the period's mean current within 2 uA;
// at the end the energy balance of eq. (15) closes (5e-5 of int |V i| dt with the plant's
// options, 1e-6 with the defaults).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "hasel/control/closed_loop.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;

namespace {

control::ClosedLoopConfig scenario(const std::string& name, const std::string& controller) {
  const std::string d = std::string(HASEL_SOURCE_DIR) + "/deploy/";
  const auto sf = control::load_scenario_file(d + "scenarios/" + name);
  return control::with_controller(sf.config,
                                  control::load_controller_file(d + "controllers/" + controller));
}

struct Deviation {
  double q_m = 0, i_A = 0, i_avg_A = 0;
  double energy_rel = 0;  // |dH - predicted| / int |V i|
  long steps = 0, rejected = 0;
  std::size_t ticks = 0;
};

// Replays the commands of `ref` (a closed loop run with the reference plant) into a simulator
// with `opt`, as run_closed_loop drives its plant, and compares with the reference's rows.
Deviation replay(const control::ClosedLoopConfig& cfg, const control::ClosedLoopResult& ref,
                 const sim::SimOptions& opt) {
  const double T = cfg.period_s;
  sim::Simulator sim(control::scaled_plant_params(cfg.plant), cfg.plant.effects,
                     cfg.plant.load_mass_kg * cfg.plant.mass_scale, opt);
  sim.reset({std::max(cfg.start_m, 0.0), 0.0, 0.0}, 0.0);
  const double H0 = sim.sample().H_J;
  control::AmplifierModel amp(cfg.amplifier);
  Deviation d;
  double Q_prev = 0;
  std::size_t next_load = 0;
  for (std::size_t k = 0; k < ref.rows.size(); ++k) {
    const double tk = static_cast<double>(k) * T;
    // The scenario's load changes at their time, as run_closed_loop applies them.
    while (next_load < cfg.plant.load_changes.size() &&
           cfg.plant.load_changes[next_load].t_s <= tk) {
      sim.advance_to(std::max(sim.time(), cfg.plant.load_changes[next_load].t_s));
      sim.set_load_mass(cfg.plant.load_changes[next_load].mass_kg * cfg.plant.mass_scale);
      ++next_load;
    }
    sim.advance_to(tk);
    const auto& r = ref.rows[k];
    const sim::SimPoint now = sim.sample();
    d.q_m = std::max(d.q_m, std::abs(now.q_m - r.q_m));
    d.i_A = std::max(d.i_A, std::abs(now.i_A - r.i_inst_A));  // at the tick instant
    if (k > 0) {
      const double i_avg = (sim.delivered_charge() - Q_prev) / T;
      const double i_avg_ref = (r.Q_C - ref.rows[k - 1].Q_C) / T;
      d.i_avg_A = std::max(d.i_avg_A, std::abs(i_avg - i_avg_ref));
    }
    Q_prev = sim.delivered_charge();
    if (k + 1 == ref.rows.size()) break;
    const double C_load = sim.model().capacitance(std::max(now.q_m, 0.0));
    sim.set_input(amp.drive(tk, T, r.v_cmd_V, C_load));
  }
  const auto& e = sim.energy();
  d.energy_rel = std::abs(sim.sample().H_J - H0 - e.predicted_change_J()) / e.abs_input_J;
  d.steps = sim.steps_taken();
  d.rejected = sim.steps_rejected();
  d.ticks = ref.rows.size();
  return d;
}

// Both option sets: the plant service's (sim::plant_tick_options: (15) to 5e-5 of
// int |V i| dt) and the simulator's defaults (to 1e-6).
void expect_within_reference(const std::string& name, const std::string& controller) {
  auto cfg = scenario(name, controller);
  cfg.plant.rtol = 1e-8;  // the reference
  const auto ref = control::run_closed_loop(cfg);
  ASSERT_FALSE(ref.failed) << ref.error;
  sim::SimOptions strict;
  strict.integrator = sim::Integrator::kRodas4;
  struct Case {
    const char* what;
    sim::SimOptions opt;
    double energy_rel;
  };
  for (const Case& c :
       {Case{"plant tick", sim::plant_tick_options(), 5e-5}, Case{"defaults", strict, 1e-6}}) {
    const Deviation d = replay(cfg, ref, c.opt);
    std::printf(
        "[%s, %s] %zu ticks: max |dq| %.3g um, |di| %.3g uA, |di_avg| %.3g uA, energy %.2g; "
        "%.2f steps/tick (%ld rejected)\n",
        name.c_str(), c.what, d.ticks, d.q_m * 1e6, d.i_A * 1e6, d.i_avg_A * 1e6, d.energy_rel,
        static_cast<double>(d.steps) / static_cast<double>(d.ticks), d.rejected);
    EXPECT_LE(d.q_m, 0.3e-6) << name << ", " << c.what;
    EXPECT_LE(d.i_A, 2e-6) << name << ", " << c.what;
    EXPECT_LE(d.i_avg_A, 2e-6) << name << ", " << c.what;
    EXPECT_LT(d.energy_rel, c.energy_rel) << name << ", " << c.what;
  }
}

}  // namespace

TEST(PlantTick, Rodas4FollowsTheReferenceAlongClosedLoopFig8) {
  expect_within_reference("fig8_ramps.json", "ida_pbc_ia.json");
}

TEST(PlantTick, Rodas4FollowsTheReferenceAlongThe7HzScenario) {
  expect_within_reference("fig10_sine_7hz.json", "ida_pbc_ia.json");
}

// Fig. 11: the +100 g load step at 2 s (a load change restarts the step control).
TEST(PlantTick, Rodas4FollowsTheReferenceThroughTheLoadStep) {
  expect_within_reference("fig11_disturbance.json", "ida_pbc_ia.json");
}

// A Rodas4 tolerance divides the error estimate: zero, a negative or a non-finite value is
// refused naming the option.
TEST(PlantTick, NonPositiveRodasToleranceIsRefusedNamingIt) {
  const auto cfg = scenario("fig8_ramps.json", "ida_pbc_ia.json");
  const auto make = [&](const sim::SimOptions& o) {
    sim::Simulator s(control::scaled_plant_params(cfg.plant), cfg.plant.effects,
                     cfg.plant.load_mass_kg, o);
  };
  for (const char* name :
       {"rodas_rtol", "rodas_kink_factor", "rodas_energy_rtol", "rodas_balance_rtol"}) {
    for (const double bad : {0.0, -1.0, std::nan("")}) {
      sim::SimOptions o = sim::plant_tick_options();
      const std::string n = name;
      (n == "rodas_rtol"          ? o.rodas_rtol
       : n == "rodas_kink_factor" ? o.rodas_kink_factor
       : n == "rodas_energy_rtol" ? o.rodas_energy_rtol
                                  : o.rodas_balance_rtol) = bad;
      try {
        make(o);
        ADD_FAILURE() << name << " = " << bad << " accepted";
      } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
      }
    }
  }
  EXPECT_NO_THROW(make(sim::plant_tick_options()));
}

// The loose set is measured on the nominal model only: with effects, Rodas4's defaults.
TEST(PlantTick, WithEffectsThePlantKeepsTheDefaultTolerances) {
  const sim::SimOptions strict, loose = sim::plant_tick_options(),
                                effects = sim::plant_tick_options(sim::Integrator::kRodas4, true);
  EXPECT_LT(strict.rodas_balance_rtol, loose.rodas_balance_rtol);
  EXPECT_EQ(effects.rodas_rtol, strict.rodas_rtol);
  EXPECT_EQ(effects.rodas_energy_rtol, strict.rodas_energy_rtol);
  EXPECT_EQ(effects.rodas_balance_rtol, strict.rodas_balance_rtol);
  EXPECT_EQ(effects.rodas_kink_factor, strict.rodas_kink_factor);
  EXPECT_EQ(effects.max_order, loose.max_order);
  EXPECT_EQ(effects.integrator, sim::Integrator::kRodas4);
}
