// Shared by the integration tests: a lockstep run's truth q, reference and command at the same
// sample times, in sample-time order (samples missing from any of the three are left out;
// arrival order does not count: Cyclone may deliver out of order while a reader catches up).
#pragma once

#include <algorithm>
#include <cstdint>
#include <map>
#include <vector>

#include "hasel/dds/dds.hpp"

namespace rig_test {

struct Trace {
  std::vector<double> t, q, qr, v;
};

inline Trace lockstep_trace(const std::vector<hasel::msg::SimTruth>& truth,
                            const std::vector<hasel::msg::Reference>& refs,
                            const std::vector<hasel::msg::VoltageCommand>& cmds) {
  std::map<int64_t, double> ref, cmd, q;
  for (const auto& x : refs) ref[x.sample_time_ns] = x.q_ref_m;
  for (const auto& x : cmds) cmd[x.sample_time_ns] = x.v_cmd_V;
  for (const auto& x : truth) q[x.sample_time_ns] = x.q_m;
  Trace tr;
  for (const auto& [t, qt] : q) {
    if (!ref.count(t) || !cmd.count(t)) continue;
    tr.t.push_back(static_cast<double>(t) * 1e-9);
    tr.q.push_back(qt);
    tr.qr.push_back(ref[t]);
    tr.v.push_back(cmd[t]);
  }
  return tr;
}

/// Median of |errors| and the like (0 for none): robust to the dips that scheduling hiccups
/// cause in the real-time runs on a loaded machine.
inline double median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace rig_test
