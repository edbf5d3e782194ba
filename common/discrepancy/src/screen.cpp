// Stage "screen": one job per candidate not yet in the model; every job's start grid screened
// by one simulation each, its best start optimised for a few iterations (first pass), and the
// best first-pass scores chosen as the finalists.
#include <algorithm>
#include <numeric>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {

std::vector<Job> candidate_jobs(const Problem& P, const State& S,
                                const std::vector<Effect>& candidates) {
  std::vector<Job> jobs;
  for (Effect c : candidates) {
    if (S.e.on(c)) continue;
    const auto& info = effect_info(c);
    Job j;
    j.effect = c;
    j.Q = P;
    j.Q.base_p = S.p;
    j.Q.base_e = S.e;
    j.Q.base_e.enable(c);
    j.Q.fp = S.fp;
    for (const auto& f : effect_free_params(c)) j.Q.fp.push_back(f);
    // Starts: the current estimate for everything already free, the grid for the new effect.
    j.starts = {S.z};
    for (const auto& pi : info.params) {
      std::vector<std::vector<double>> next;
      for (const auto& s : j.starts)
        for (double v0 : pi.starts) {
          auto z = s;
          z.push_back(v0 / pi.scale);
          next.push_back(z);
        }
      j.starts = next;
    }
    jobs.push_back(std::move(j));
  }
  return jobs;
}

Round screen(int number, std::vector<Job> jobs, double lnn, const DiagnoseOptions& opt,
             const std::function<void(const Job&, const char*)>& report) {
  Round R;
  R.number = number;
  R.jobs = std::move(jobs);
  auto& J = R.jobs;
  parallel_for(J.size(), opt.num_threads, [&](std::size_t k) {
    Job& j = J[k];
    const auto tc = std::chrono::steady_clock::now();
    j.screened = screen_starts(j.Q, j.starts);
    j.z = j.starts[j.screened.front().second];
    j.chi2 = optimise(j.Q, j.z, opt.screen_iterations, 1, &j.iterations);
    j.fo = finish(j.Q, j.z);
    j.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tc).count();
    if (report) report(j, "pass 1");
  });
  std::vector<std::size_t> order(J.size());
  std::iota(order.begin(), order.end(), 0);
  auto score_of = [&](const Job& j) {
    return j.fo.fit.total() + j.Q.fp.size() * lnn + j.fo.hold.total();
  };
  std::sort(order.begin(), order.end(),
            [&](std::size_t a, std::size_t b) { return score_of(J[a]) < score_of(J[b]); });
  const std::size_t nfin =
      std::min<std::size_t>(order.size(), static_cast<std::size_t>(std::max(2, opt.finalists)));
  for (std::size_t r = 0; r < nfin; ++r) {
    J[order[r]].finalist = true;
    R.finalists.push_back(order[r]);
  }
  return R;
}

}  // namespace hasel::discrepancy::stages
