// Stage "fit": the finalists of a round optimised to convergence from their first-pass point
// and from the next-best screened starts; the best of them kept with its standard errors.
#include <algorithm>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {

void fit_finalists(Round& R, const DiagnoseOptions& opt,
                   const std::function<void(const Job&, const char*)>& report) {
  parallel_for(R.finalists.size(), opt.num_threads, [&](std::size_t r) {
    Job& j = R.jobs[R.finalists[r]];
    const auto tc = std::chrono::steady_clock::now();
    std::vector<double> best_z = j.z;
    double best = optimise(j.Q, best_z, opt.max_iterations, 1, &j.iterations);
    const int more =
        std::min<int>(std::max(1, opt.optimise_starts), static_cast<int>(j.screened.size()));
    for (int s = 1; s < more; ++s) {
      std::vector<double> z = j.starts[j.screened[static_cast<std::size_t>(s)].second];
      const double c = optimise(j.Q, z, opt.max_iterations, 1, &j.iterations);
      if (c < best) {
        best = c;
        best_z = z;
      }
    }
    j.fo = finish(j.Q, best_z);
    j.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - tc).count();
    if (report) report(j, "final ");
  });
}

}  // namespace hasel::discrepancy::stages
