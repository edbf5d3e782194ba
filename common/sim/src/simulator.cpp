// The simulator's public API, its contact logic (the stops at rest and full zip), the energy
// account and the sensor-delay history; the integrators are in cvode_stepper.cpp and
// rosenbrock_stepper.cpp (SimOptions::integrator).
#include "hasel/sim/simulator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "simulator_impl.hpp"

namespace hasel::sim {

using namespace detail;

const char* to_string(Contact c) {
  switch (c) {
    case Contact::kNone:
      return "none";
    case Contact::kRest:
      return "rest";
    case Contact::kFullZip:
      return "full_zip";
  }
  return "?";
}

const char* to_string(Integrator i) {
  switch (i) {
    case Integrator::kCvode:
      return "cvode";
    case Integrator::kRodas4:
      return "rodas4";
  }
  return "?";
}

Integrator parse_integrator(const std::string& name) {
  if (name == "cvode") return Integrator::kCvode;
  if (name == "rodas4") return Integrator::kRodas4;
  throw std::invalid_argument("integrator '" + name + "': must be cvode or rodas4");
}

SimOptions plant_tick_options(Integrator integrator, bool with_effects) {
  SimOptions o;
  o.integrator = integrator;
  o.max_steps_per_call = 50000;
  o.max_order = 3;
  if (with_effects) return o;  // Rodas4's defaults: the loose set is measured without effects
  o.rodas_rtol = 1e-3;
  o.rodas_energy_rtol = 1.0;
  o.rodas_balance_rtol = 1e-2;
  o.rodas_kink_factor = 2.0;
  return o;
}

namespace {
/// The output effects (sensor_baseline_drift, current_offset, dielectric_absorption) are fitted
/// by the discrepancy workflow on its outputs; this simulator does not produce them, and a
/// model file that carries one is refused rather than simulated without it.
const model::EffectParams& simulated_effects(const model::EffectParams& e) {
  if (model::any_output_effect(e)) {
    std::string names;
    for (auto x : {model::Effect::kSensorBaselineDrift, model::Effect::kCurrentOffset,
                   model::Effect::kDielectricAbsorption})
      if (e.on(x)) names += std::string(names.empty() ? "" : ", ") + model::effect_spec(x).name;
    throw std::invalid_argument(
        "Simulator: effect(s) " + names +
        " act on the measured outputs only and are not simulated here (remove them from the model "
        "file's effects, or use hasel diagnose / the quasi-static integrator)");
  }
  return e;
}

/// The Rodas4 tolerances divide the error estimate: each must be a positive finite number.
const SimOptions& checked(const SimOptions& o) {
  const std::pair<const char*, double> tolerances[] = {
      {"rodas_rtol", o.rodas_rtol},
      {"rodas_kink_factor", o.rodas_kink_factor},
      {"rodas_energy_rtol", o.rodas_energy_rtol},
      {"rodas_balance_rtol", o.rodas_balance_rtol}};
  for (const auto& [name, value] : tolerances)
    if (!(value > 0 && std::isfinite(value)))
      throw std::invalid_argument(std::string("SimOptions::") + name + " = " +
                                  std::to_string(value) + ": must be positive and finite");
  return o;
}
}  // namespace

Simulator::Impl::Impl(model::ModelParams p, model::EffectParams e, double m, SimOptions o)
    : params(p),
      effects(simulated_effects(e)),
      with_effects(e.any()),
      n(e.any() ? kNE : kN),
      C0(model::HaselModel(p, 0.1).capacitance(0.0)),
      model(p, model_mass(e, m)),
      jet_model(p.cast<Jet>(), Jet(model_mass(e, m))),
      jet_model_e(p.cast<JetE>(), JetE(model_mass(e, m))),
      jet_effects(e.map<JetE>([](double x) { return JetE(x); })),
      options(checked(o)),
      q_max(model.full_zip_stroke()),
      table(p, model_mass(e, m), q_max) {
  auto& a = atol;
  a[0] = o.atol_q_m;
  a[1] = o.atol_p_kgmps;
  a[2] = o.atol_Q_C;
  a[3] = a[4] = a[5] = o.atol_energy_J;
  // int |V i| dt is only the scale of the energy-balance error: kept out of the error test
  // and the Newton convergence test (a huge tolerance gives it zero weight), since its
  // kink at every sign change of the current cost error-test failures (bench: 3131 -> 2603
  // steps). It is integrated on the steps the other states choose. 1e100, not 1e300: with
  // the weight 1e-300 every weighted norm squares a product near 1e-300 and underflows
  // into subnormals, which the FPU handles in microcode; that alone took 13 % of the
  // closed-loop Fig. 8 (1.87 -> 1.62 s CPU, the same steps to the last one, as with
  // flush-to-zero). (x 1e-100)^2 stays normal and is still nothing beside the other terms.
  a[6] = 1e100;
  if (with_effects) {
    a[kY] = o.atol_Q_C / C0;  // y is a voltage: the charge tolerance over C(0)
    a[kXc] = o.atol_q_m;
    a[kW] = 1e-9;
    a[kEEff] = a[kEThr] = o.atol_energy_J;
    a[kQDel] = o.atol_Q_C;
  }
  if (o.integrator == Integrator::kCvode) setup_cvode();
}

/// Net force -dH/dq (without damping and friction), the contact release criterion.
double Simulator::Impl::net_force(const double* x) const {
  if (with_effects) {
    const auto terms = model.stroke_terms(x[0]);
    const double Vc = x[2] / terms.C;
    const auto r = model::effect_rates(effects, C0, x[0], x[1] / model.mass(), terms.C, terms.dC_dq,
                                       Vc, x[kY], x[kXc], x[kW]);
    return -(terms.dHs_dq - model::electrostatic_square(effects, Vc * Vc) * terms.dC_dq / 2 +
             model.mass() * params.g_m_per_s2 + r.dH_dq);
  }
  const model::State s{x[0], x[1], x[2]};
  return -model.gradient(s).q;
}

/// Energy stored in the effect branches at state x.
double Simulator::Impl::effect_storage(const double* x) const {
  if (!with_effects) return 0.0;
  const auto terms = model.stroke_terms(x[0]);
  return model::effect_rates(effects, C0, x[0], x[1] / model.mass(), terms.C, terms.dC_dq,
                             x[2] / terms.C, x[kY], x[kXc], x[kW])
      .stored;
}

// Decide the contact mode from the state (at start, after jumps and at roots).
void Simulator::Impl::settle_contact() {
  const double q = y[0];
  const double F = net_force(y.data());
  if (mode == Contact::kNone) {
    if (q <= 0.0 && y[1] <= 0.0) {
      pin(Contact::kRest, 0.0);
      if (F > 0.0) release();
    } else if (q >= q_max && y[1] >= 0.0) {
      pin(Contact::kFullZip, q_max);
      if (F < 0.0) release();
    }
  } else if (mode == Contact::kRest && F > 0.0) {
    release();
  } else if (mode == Contact::kFullZip && F < 0.0) {
    release();
  }
}

void Simulator::Impl::pin(Contact c, double q_stop) {
  const double loss = y[1] * y[1] / (2.0 * model.mass());
  energy.impact_J += loss;
  y[0] = q_stop;
  y[1] = 0.0;
  mode = c;
  events.push_back({t, c, true, loss});
}

void Simulator::Impl::release() {
  events.push_back({t, mode, false, 0.0});
  mode = Contact::kNone;
}

void Simulator::Impl::sync_energy() {
  energy.input_J = y[3];
  energy.damping_J = y[4];
  energy.resistive_J = y[5];
  energy.abs_input_J = y[6];
  if (with_effects) {
    energy.effect_dissipation_J = y[kEEff];
    energy.threshold_work_J = y[kEThr];
  }
}

void Simulator::Impl::record_history() {
  if (!effects.on(model::Effect::kSensorDelay)) return;
  if (!q_history.empty() && q_history.back().first >= t)
    q_history.back() = {t, y[0]};
  else
    q_history.emplace_back(t, y[0]);
  // Keep what q(t - tau) can still need (one entry before t - tau).
  const double keep = t - effects[model::EffectParamId::kDelay];
  std::size_t drop = 0;
  while (drop + 1 < q_history.size() && q_history[drop + 1].first <= keep) ++drop;
  if (drop > 256) q_history.erase(q_history.begin(), q_history.begin() + static_cast<long>(drop));
}

/// q(t - tau_d), linear interpolation in the history (sensor_delay); q otherwise.
double Simulator::Impl::measured_stroke() const {
  if (!effects.on(model::Effect::kSensorDelay) || q_history.empty()) return y[0];
  const double tq = t - effects[model::EffectParamId::kDelay];
  if (tq <= q_history.front().first) return q_history.front().second;
  if (tq >= q_history.back().first) return q_history.back().second;
  const auto it = std::lower_bound(q_history.begin(), q_history.end(), tq,
                                   [](const auto& a, double v) { return a.first < v; });
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double f = (tq - a.first) / (b.first - a.first);
  return (1 - f) * a.second + f * b.second;
}

// Handle a root CVODE returned at (t, y): pin on the stop reached or release from it.
void Simulator::Impl::process_root(const int found[2]) {
  if (mode == Contact::kNone) {
    if (found[0])
      pin(Contact::kRest, 0.0);
    else if (found[1])
      pin(Contact::kFullZip, q_max);
    const double F = net_force(y.data());
    if ((mode == Contact::kRest && F > 0.0) || (mode == Contact::kFullZip && F < 0.0)) release();
  } else {
    release();
  }
  needs_init = true;
  mode_decided = true;
}

void Simulator::Impl::sliver_step(double t1) {
  std::array<double, kNE> d{};
  const double V = voltage_at(t);
  if (with_effects)
    rhs_effects<double>(model, effects, y.data(), V, d.data());
  else
    rhs<double>(model, y.data(), V, d.data());
  const double dt = t1 - t;
  for (int k = 0; k < n; ++k) y[static_cast<std::size_t>(k)] += dt * d[static_cast<std::size_t>(k)];
  t = t1;
}

void Simulator::Impl::advance_to(double t_end) {
  if (!(t_end >= t)) throw SimulatorError("advance_to: time must not go back");
  if (options.integrator == Integrator::kCvode)
    advance_cvode(t_end);
  else
    advance_rosenbrock(t_end);
  sync_energy();
  record_history();
}

Simulator::Simulator(model::ModelParams params, double load_mass_kg, SimOptions options)
    : Simulator(params, model::EffectParams{}, load_mass_kg, options) {}

Simulator::Simulator(model::ModelParams params, model::EffectParams effects, double load_mass_kg,
                     SimOptions options) {
  if (!(load_mass_kg > 0) || !std::isfinite(load_mass_kg))
    throw SimulatorError("load mass must be positive and finite");
  impl_ = std::make_unique<Impl>(params, effects, load_mass_kg, options);
  reset();
}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

void Simulator::reset(const model::State& x0, double t0_s) {
  auto& m = *impl_;
  m.t = t0_s;
  m.y = {x0.q, x0.p, x0.Q, 0, 0, 0, 0};
  if (m.with_effects) {
    // Branches at rest with the electrodes: V2 = Q/C, x_c = q, w = 0 (virgin hysteresis).
    m.y[kY] = x0.Q / m.C0;
    m.y[kXc] = x0.q;
    m.y[kQDel] = x0.Q;
  }
  m.q_history.clear();
  m.record_history();
  m.energy = {};
  m.events.clear();
  m.mode = Contact::kNone;
  m.needs_init = true;
}

void Simulator::set_voltage(double v_V) {
  if (!std::isfinite(v_V)) throw SimulatorError("set_voltage: voltage is not finite");
  auto& m = *impl_;
  if (!m.held || m.held_v != v_V) m.needs_init = true;
  m.held = true;
  m.held_v = v_V;
}

void Simulator::set_input(PiecewiseLinear signal) {
  // Always a restart, even when the new signal continues the old one: keeping CVODE's history
  // across the control periods of the plant simulator (one piece per period, a kink at its
  // start) was tried and took more steps (about 137 per 1 ms period against 120 with the
  // restart, closed-loop Fig. 8): high-order steps fail their error test at every kink.
  // Tried again with nonlin_conv_coef 0.01 (and a knot at the period end, so that CVODE
  // stops there): 3 % fewer steps (824000 against 852000 over Fig. 8's 11.5 s) but 14 % more
  // error-test failures, 6 times the convergence failures and 2 % more instructions; a
  // CVodeSetInitStep after the restart (previous last step, or 1 % .. 30 % of r C) instead
  // of CVODE's own estimate did not help either (0 .. +1 % steps, up to 60 % more error-test
  // failures).
  impl_->input = std::move(signal);
  impl_->held = false;
  impl_->needs_init = true;
}

void Simulator::set_load_mass(double m_kg) {
  if (!(m_kg > 0) || !std::isfinite(m_kg))
    throw SimulatorError("set_load_mass: mass must be positive and finite");
  auto& m = *impl_;
  const model::State x{m.y[0], m.y[1], m.y[2]};
  const double h_before = m.model.hamiltonian(x) + m.effect_storage(m.y.data());
  const double mm = Impl::model_mass(m.effects, m_kg);
  m.model.set_mass(mm);
  m.jet_model.set_mass(Jet(mm));
  m.jet_model_e.set_mass(JetE(mm));
  m.table.set_mass(mm);
  m.energy.load_change_J += m.model.hamiltonian(x) + m.effect_storage(m.y.data()) - h_before;
  m.needs_init = true;
}

void Simulator::advance_to(double t_s) { impl_->advance_to(t_s); }
double Simulator::time() const { return impl_->t; }
model::State Simulator::state() const { return {impl_->y[0], impl_->y[1], impl_->y[2]}; }
double Simulator::voltage() const { return impl_->voltage_at(impl_->t); }
double Simulator::load_mass() const { return impl_->model.mass(); }
Contact Simulator::contact() const { return impl_->mode; }
const EnergyAccount& Simulator::energy() const { return impl_->energy; }
const std::vector<ContactEvent>& Simulator::contact_events() const { return impl_->events; }
const model::HaselModel& Simulator::model() const { return impl_->model; }
long Simulator::steps_taken() const { return impl_->steps; }
long Simulator::steps_rejected() const { return impl_->rejected; }
double Simulator::delivered_charge() const {
  return impl_->with_effects ? impl_->y[kQDel] : impl_->y[2];
}
const model::EffectParams& Simulator::effects() const { return impl_->effects; }

SimPoint Simulator::sample() const {
  const auto x = state();
  const double V = voltage();
  const auto& mdl = impl_->model;
  const auto terms = mdl.stroke_terms(x.q);
  const double u = (V - x.Q / terms.C) / mdl.params().r_ohm;
  if (!impl_->with_effects)
    return {impl_->t, V, x.q, x.p, x.Q, u, mdl.hamiltonian(x, terms), impl_->mode, x.q};
  const double i = model::amplifier_current(impl_->effects, u);
  const double H = mdl.hamiltonian(x, terms) + impl_->effect_storage(impl_->y.data());
  return {impl_->t, V, x.q, x.p, x.Q, i, H, impl_->mode, impl_->measured_stroke()};
}

std::vector<SimPoint> simulate(const model::ModelParams& params, double load_mass_kg,
                               const PiecewiseLinear& input, double duration_s,
                               double output_rate_Hz, const std::vector<LoadChange>& loads,
                               const SimOptions& options, EnergyAccount* energy_out) {
  return simulate(params, model::EffectParams{}, load_mass_kg, input, duration_s, output_rate_Hz,
                  loads, options, energy_out);
}

std::vector<SimPoint> simulate(const model::ModelParams& params, const model::EffectParams& effects,
                               double load_mass_kg, const PiecewiseLinear& input, double duration_s,
                               double output_rate_Hz, const std::vector<LoadChange>& loads,
                               const SimOptions& options, EnergyAccount* energy_out) {
  if (!(output_rate_Hz > 0)) throw SimulatorError("output rate must be positive");
  Simulator sim(params, effects, load_mass_kg, options);
  sim.set_input(input);
  const auto n = static_cast<std::size_t>(std::floor(duration_s * output_rate_Hz + 1e-9));
  std::vector<SimPoint> out;
  out.reserve(n + 1);
  out.push_back(sim.sample());
  std::size_t next_load = 0;
  for (std::size_t k = 1; k <= n; ++k) {
    const double tk = static_cast<double>(k) / output_rate_Hz;
    while (next_load < loads.size() && loads[next_load].t_s <= tk) {
      sim.advance_to(std::max(sim.time(), loads[next_load].t_s));
      sim.set_load_mass(loads[next_load].mass_kg);
      ++next_load;
    }
    sim.advance_to(tk);
    out.push_back(sim.sample());
  }
  if (energy_out) *energy_out = sim.energy();
  return out;
}

}  // namespace hasel::sim
