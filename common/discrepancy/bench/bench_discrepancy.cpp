// Benchmark of the discrepancy workflow.
//
//   bench_discrepancy [duration_s [rate_Hz]]   full diagnosis (all candidates) of a steps record
//                                              with a hidden charge_retention effect (default
//                                              60 s at 1 kHz, + half as long held out); prints
//                                              the data, the wall time, the per-candidate times
//                                              and the verdict on the 60 s target.
//   bench_discrepancy --suite [--quick] [--only LABEL] [--verbose] [--threads N]
//                                              synthetic evaluation suite (suite.hpp): naming
//                                              accuracy, false-discovery rate, confusion table.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"
#include "suite.hpp"

namespace {

using Clock = std::chrono::steady_clock;

int run_benchmark(double duration, double rate) {
  using namespace hasel;
  const auto truth = identify::synthetic_truth();
  discrepancy::EffectParams eff;
  eff.enable(discrepancy::Effect::kChargeRetention);
  eff[discrepancy::EffectParamId::kRetKappa] = 0.3;
  eff[discrepancy::EffectParamId::kRetTau] = 1.0;
  const auto t0 = Clock::now();
  auto a = discrepancy::synthetic_record(truth, eff, 0.2, 0, duration, rate, 5000, 1e-6, 2e-6, 1);
  auto b =
      discrepancy::synthetic_record(truth, eff, 0.2, 1, duration / 2, rate, 5000, 1e-6, 2e-6, 2);
  identify::PrepareOptions po;
  po.target_rate_Hz = 0;
  std::vector<identify::PreparedExperiment> fit{identify::prepare_experiment(a, po)},
      hold{identify::prepare_experiment(b, po)};
  const double t_data = std::chrono::duration<double>(Clock::now() - t0).count();
  std::printf(
      "data: fit %.0f s at %.0f Hz (%zu samples), held out %.0f s (%zu samples); generated in %.1f "
      "s\n",
      duration, rate, fit[0].size(), duration / 2, hold[0].size(), t_data);
  std::fflush(stdout);
  model::ModelFile mf;
  mf.params = truth;
  discrepancy::DiagnoseOptions o;
  o.progress = [](const std::string& s) {
    std::printf("%s\n", s.c_str());
    std::fflush(stdout);
  };
  const auto d = discrepancy::diagnose(mf, fit, hold, o);
  std::printf("\nper candidate (round, pass, iterations, seconds of one thread):\n");
  for (const auto& c : d.candidates)
    std::printf("  %d %-24s %-10s %3d it  %6.2f s  explains %6.1f %%\n", c.round, c.effect.c_str(),
                c.finalist ? "final" : "first pass", c.iterations, c.seconds, 100 * c.explained);
  for (const auto& R : d.experiments)
    std::printf("  %-28s %s: native %.0f Hz, fitted at %.1f Hz, %.2f %% masked\n", R.source.c_str(),
                R.holdout ? "held out" : "fit     ", R.native_rate_Hz, R.fit_rate_Hz,
                100 * R.masked_fraction);
  const bool ok = d.verdict == "named" && !d.effects.empty() && d.effects[0] == "charge_retention";
  std::printf(
      "\nfull diagnosis of %.0f s at %.0f Hz (+ %.0f s held out): %.1f s wall, verdict %s %s "
      "(%s)\n",
      duration, rate, duration / 2, d.seconds, d.verdict.c_str(),
      d.effects.empty() ? "" : d.effects[0].c_str(), ok ? "correct" : "WRONG");
  std::printf("target (issue 7: all candidates, 60 s at 1 kHz, < 60 s wall): %s\n",
              duration >= 60 && rate >= 1000 ? (d.seconds < 60 ? "MET" : "MISSED")
                                             : "n/a (not the target size)");
  return ok ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], "--suite") == 0) {
    bool quick = false;
    bool verbose = false;
    int threads = 2;
    std::string only;
    for (int k = 2; k < argc; ++k) {
      if (std::strcmp(argv[k], "--quick") == 0)
        quick = true;
      else if (std::strcmp(argv[k], "--verbose") == 0)
        verbose = true;
      else if (std::strcmp(argv[k], "--threads") == 0 && k + 1 < argc)
        threads = std::atoi(argv[++k]);
      else if (std::strcmp(argv[k], "--only") == 0 && k + 1 < argc)
        only = argv[++k];
      else {
        std::fprintf(stderr, "bench_discrepancy: unknown argument '%s'\n", argv[k]);
        return 2;
      }
    }
    return hasel::discrepancy::bench::run_suite(quick, threads, only, verbose);
  }
  const double duration = argc > 1 ? std::atof(argv[1]) : 60.0;
  const double rate = argc > 2 ? std::atof(argv[2]) : 1000.0;
  return run_benchmark(duration, rate);
}
