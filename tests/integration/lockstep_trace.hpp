// Shared by the integration tests: a lockstep run's truth q, reference and command at the same
// sample times (samples missing from any of the three are left out).
#pragma once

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
  std::map<int64_t, double> ref, cmd;
  for (const auto& x : refs) ref[x.sample_time_ns] = x.q_ref_m;
  for (const auto& x : cmds) cmd[x.sample_time_ns] = x.v_cmd_V;
  Trace tr;
  for (const auto& x : truth) {
    if (!ref.count(x.sample_time_ns) || !cmd.count(x.sample_time_ns)) continue;
    tr.t.push_back(static_cast<double>(x.sample_time_ns) * 1e-9);
    tr.q.push_back(x.q_m);
    tr.qr.push_back(ref[x.sample_time_ns]);
    tr.v.push_back(cmd[x.sample_time_ns]);
  }
  return tr;
}

}  // namespace rig_test
