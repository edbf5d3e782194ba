// Benchmark: full diagnosis of a 60 s record at 1 kHz with a hidden charge-retention effect.
#include <chrono>
#include <cstdio>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"

int main(int argc, char** argv) {
  using namespace hasel;
  const double duration = argc > 1 ? std::atof(argv[1]) : 60.0;
  const double rate = argc > 2 ? std::atof(argv[2]) : 1000.0;
  const auto truth = identify::synthetic_truth();
  discrepancy::EffectParams eff;
  eff.enable(discrepancy::Effect::kChargeRetention);
  eff[discrepancy::EffectParamId::kRetKappa] = 0.3;
  eff[discrepancy::EffectParamId::kRetTau] = 1.0;
  const auto t0 = std::chrono::steady_clock::now();
  auto a = discrepancy::synthetic_record(truth, eff, 0.2, 0, duration, rate, 5000, 1e-6, 2e-6, 1);
  auto b = discrepancy::synthetic_record(truth, eff, 0.2, 1, duration / 2, rate, 5000, 1e-6, 2e-6, 2);
  identify::PrepareOptions po;
  po.target_rate_Hz = 0;
  std::vector<identify::PreparedExperiment> fit{identify::prepare_experiment(a, po)},
      hold{identify::prepare_experiment(b, po)};
  const double t_data = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  model::ModelFile mf;
  mf.params = truth;
  discrepancy::DiagnoseOptions o;
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); std::fflush(stdout); };
  const auto d = discrepancy::diagnose(mf, fit, hold, o);
  std::printf("data generation %.2f s; diagnosis of %.0f s at %.0f Hz (+ %.0f s held out): %.2f s, verdict %s %s\n",
              t_data, duration, rate, duration / 2, d.seconds, d.verdict.c_str(),
              d.effects.empty() ? "" : d.effects[0].c_str());
  return 0;
}
