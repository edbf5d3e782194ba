#include "hasel/identify/synthetic.hpp"

#include <string>

#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::identify {

model::ModelParams synthetic_truth() {
  model::ModelParams p = model::default_rig_params();
  p.h.phi1_m_per_kg = 2e-3;  // 0.2 mm/kg: small, but every coefficient is then non-zero
  return p;
}

io::Experiment synthetic_experiment(const model::ModelParams& truth, double mass_kg, double volts,
                                    const SyntheticOptions& opt, std::mt19937& rng) {
  const double r = opt.ramp_s;
  const double V2 = 0.6 * volts;
  sim::PiecewiseLinear input({0.0, 0.1, 0.1 + r, 0.7, 0.7 + r, 1.1, 1.1 + r, 1.6, 1.6 + r, 2.0},
                             {0.0, 0.0, volts, volts, 0.0, 0.0, V2, V2, 0.0, 0.0});
  const double duration = 2.0;
  // max_step: without it CVODE (common/sim, SUNDIALS 6.4) fails its error test at the first
  // input kink after a pinned rest interval ("At t = 0.1 and h = 3e-08 ... hmin"); a bounded
  // step avoids that and costs little here.
  sim::SimOptions so;
  so.max_step_s = 1e-3;
  const auto pts = sim::simulate(truth, mass_kg, input, duration, opt.rate_Hz, {}, so);
  std::normal_distribution<double> nq(0.0, opt.q_noise_m), ni(0.0, opt.i_noise_A),
      nv(0.0, opt.v_noise_V);
  io::Experiment e;
  std::vector<double> t, v, q, i;
  for (const auto& s : pts) {
    t.push_back(s.t_s);
    v.push_back(s.v_V + nv(rng));
    q.push_back(s.q_m + nq(rng));
    i.push_back(s.i_A + ni(rng));
  }
  e.columns = {"t_s", "v_V", "q_m", "i_A"};
  e.values = {t, v, q, i};
  e.meta = {{"load_mass_kg", mass_kg},
            {"description", "synthetic, " + std::to_string(volts) + " V"}};
  e.source = "synthetic(m=" + std::to_string(mass_kg).substr(0, 5) +
             " kg, V=" + std::to_string(static_cast<int>(volts)) + " V)";
  return e;
}

std::vector<io::Experiment> paper_design(const model::ModelParams& truth,
                                         const SyntheticOptions& opt) {
  std::mt19937 rng(opt.seed);
  std::vector<io::Experiment> out;
  for (double m : {0.150, 0.200, 0.250})
    for (double V : {4000.0, 5000.0, 6000.0})
      out.push_back(synthetic_experiment(truth, m, V, opt, rng));
  return out;
}

}  // namespace hasel::identify
