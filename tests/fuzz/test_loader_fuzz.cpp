// Fuzz of the file loaders (issue: the rig under faults): seeded random mutations of a valid
// experiment CSV, model JSON and scenario JSON, each fed to its loader and, when it loads, to
// what the tools then do with it (the CSV as `hasel simulate --input-csv`'s input, the model in
// a simulated step, the scenario in a closed-loop run with IDA-PBC + IA). Every case must
// either fail with the loader's or the run's own error (what a tool reports with a non-zero
// exit status) or produce finite output: no crash (under .ci/sanitize: no sanitizer report),
// no exception of another type, no non-finite number in what a successful run returns.
//
// Bounded and reproducible: HASEL_FUZZ_SEED (default 20261217) and HASEL_FUZZ_COUNT mutations
// per file (default 150) pick the cases; a failure names the case's seed and index and writes
// the mutated file under testing::TempDir().
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "hasel/control/closed_loop.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/input_signal.hpp"
#include "hasel/sim/open_loop.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;
namespace fs = std::filesystem;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

// splitmix64: the same cases on every platform.
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed) {}
  uint64_t next() {
    uint64_t z = (s_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  size_t below(size_t n) { return n == 0 ? 0 : static_cast<size_t>(next() % n); }

 private:
  uint64_t s_;
};

uint64_t env_u64(const char* name, uint64_t def) {
  const char* v = std::getenv(name);
  return v && *v ? std::strtoull(v, nullptr, 10) : def;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Tokens a file's numbers and structure are replaced by: the values that broke loaders before
// (non-finite, huge, negative, zero, denormal) and the syntax around them.
const std::vector<std::string> kTokens = {"nan",        "NaN",
                                          "inf",        "-inf",
                                          "1e308",      "-1e308",
                                          "1e309",      "1e-320",
                                          "0",          "-0",
                                          "-1",         "1e9",
                                          "1e18",       "18446744073709551616",
                                          "\"\"",       "\"x\"",
                                          "null",       "true",
                                          "[]",         "{}",
                                          ",",          ":",
                                          "\"",         "{",
                                          "}",          "[",
                                          "]",          "\n",
                                          "\r\n",       ",,",
                                          " ",          "e",
                                          "-",          ".",
                                          "0x10",       "1,5",
                                          "\t",         "\"geometry\"",
                                          "\"foo\": 1,"};

// One mutation of `s`: replace a number, insert a token, delete or duplicate a span, flip a
// byte, or truncate; one per case, two or three in a quarter of the cases.
std::string mutate(std::string s, Rng& rng) {
  const int n = rng.below(4) == 0 ? 2 + static_cast<int>(rng.below(2)) : 1;  // mostly one
  for (int k = 0; k < n && !s.empty(); ++k) {
    const size_t at = rng.below(s.size());
    switch (rng.below(6)) {
      case 0: {  // replace the number (or word) around `at` by a token
        size_t a = at, b = at;
        const auto numch = [](char c) {
          return std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '+' ||
                 c == '_';
        };
        while (a > 0 && numch(s[a - 1])) --a;
        while (b < s.size() && numch(s[b])) ++b;
        s.replace(a, b - a, kTokens[rng.below(kTokens.size())]);
        break;
      }
      case 1:
        s.insert(at, kTokens[rng.below(kTokens.size())]);
        break;
      case 2:
        s.erase(at, 1 + rng.below(16));
        break;
      case 3: {
        const size_t len = 1 + rng.below(std::min<size_t>(64, s.size() - at));
        s.insert(at, s.substr(at, len));
        break;
      }
      case 4:
        s[at] = static_cast<char>(rng.next() & 0xff);
        break;
      case 5:
        s.resize(at);
        break;
    }
  }
  return s;
}

bool finite_points(const std::vector<sim::SimPoint>& pts) {
  for (const auto& p : pts) {
    for (double x : {p.t_s, p.v_V, p.q_m, p.p_kgmps, p.Q_C, p.i_A, p.H_J}) {
      if (!std::isfinite(x)) return false;
    }
  }
  return !pts.empty();
}

// Runs `cases` mutations of `base` through `check` (written to `file` first). `check` returns
// "" when the case ended well (a clean error, or finite output), else what went wrong;
// the loaders' and the run's own error types count as clean errors, any other is a failure.
void fuzz(const std::string& what, const std::string& base, const std::string& file,
          const std::function<std::string(const std::string& path)>& check) {
  const uint64_t seed = env_u64("HASEL_FUZZ_SEED", 20261217);
  const uint64_t count = env_u64("HASEL_FUZZ_COUNT", 150);
  Rng rng(seed ^ std::hash<std::string>{}(what));
  // The unmutated file loads and runs (else the fuzz tests nothing).
  {
    std::ofstream(file, std::ios::binary) << base;
    ASSERT_EQ(check(file), "") << what << ": the valid file itself";
  }
  uint64_t loaded = 0, refused = 0;
  for (uint64_t k = 0; k < count; ++k) {
    const std::string m = mutate(base, rng);
    std::ofstream(file, std::ios::binary | std::ios::trunc) << m;
    std::string bad;
    try {
      bad = check(file);
      if (bad.empty()) ++loaded;
    } catch (const io::CsvError&) {
      ++refused;
    } catch (const model::ModelFileError&) {
      ++refused;
    } catch (const control::ConfigFileError&) {
      ++refused;
    } catch (const sim::SimulatorError&) {
      ++refused;
    } catch (const std::exception& e) {
      bad = std::string("an exception that is not the loader's own error: ") + e.what();
    }
    if (!bad.empty()) {
      const std::string keep = testing::TempDir() + "fuzz_" + what + "_" + std::to_string(k);
      std::ofstream(keep, std::ios::binary) << m;
      ADD_FAILURE() << what << " case " << k << " (seed " << seed << "): " << bad
                    << "\n  the file: " << keep;
    }
  }
  std::cout << "  " << what << ": " << count << " mutations, " << loaded
            << " loaded and ran with finite output, " << refused
            << " refused with the loader's or the run's error\n";
}

std::string tmp(const std::string& name) { return testing::TempDir() + "loader_fuzz_" + name; }

}  // namespace

TEST(LoaderFuzz, ExperimentCsvAsASimulationInput) {
  // A valid experiment CSV as hasel simulate writes it: 0.03 s of a 1 ms ramp to 5 kV.
  const auto pts = sim::simulate(model::default_rig_params(), 0.2,
                                 sim::ramp_input(0.0, 5000.0, 0.01, 0.001, 0.03), 0.03, 1000);
  const std::string path = tmp("base.csv");
  io::write_experiment(sim::to_experiment(pts), path);
  fs::remove(io::meta_path_for(path));
  const std::string base = slurp(path);
  sim::SimOptions opt;
  opt.integrator = sim::Integrator::kRodas4;
  fuzz("csv", base, tmp("case.csv"), [&](const std::string& p) -> std::string {
    const io::Experiment e = io::read_experiment(p);
    // The CSV reader keeps nan/inf cells (documented); the input refuses them, as
    // hasel simulate --input-csv does (std::invalid_argument -> its error).
    sim::PiecewiseLinear input;
    try {
      input = sim::PiecewiseLinear(e.column("t_s"), e.column("v_V"));
    } catch (const std::invalid_argument&) {
      return "";
    }
    const auto out = sim::simulate(model::default_rig_params(), 0.2, input, 0.02, 1000, {}, opt);
    return finite_points(out) ? "" : "the simulation returned non-finite values";
  });
}

TEST(LoaderFuzz, ModelJsonInASimulatedStep) {
  const std::string base = slurp(kSrc + "/deploy/models/default_rig.json");
  ASSERT_FALSE(base.empty());
  sim::SimOptions opt;
  opt.integrator = sim::Integrator::kRodas4;
  const auto input = sim::ramp_input(0.0, 3000.0, 0.002, 0.001, 0.02);
  fuzz("model", base, tmp("model.json"), [&](const std::string& p) -> std::string {
    const model::ModelFile m = model::load_model_file(p);
    const auto out = sim::simulate(m.params, 0.2, input, 0.02, 1000, {}, opt);
    return finite_points(out) ? "" : "a loaded model simulated to non-finite values";
  });
}

TEST(LoaderFuzz, ScenarioJsonInAClosedLoopRun) {
  const std::string base = slurp(kSrc + "/deploy/scenarios/fig8_ramps.json");
  ASSERT_FALSE(base.empty());
  const control::ControllerFile ctl =
      control::load_controller_file(kSrc + "/deploy/controllers/ida_pbc_ia.json");
  fuzz("scenario", base, tmp("scenario.json"), [&](const std::string& p) -> std::string {
    control::ClosedLoopConfig cfg =
        control::with_controller(control::load_scenario_file(p).config, ctl);
    // The first 30 ms (the whole run is the scenario's; its size is checked by the run).
    cfg.duration_s = 0.03;
    const control::ClosedLoopResult r = control::run_closed_loop(cfg);
    if (r.failed) return "";  // the run's own error, reported by the tools with status 1
    if (r.rows.empty()) return "a closed-loop run returned no rows";
    for (const auto& row : r.rows) {
      for (double x : {row.t_s, row.v_V, row.q_m, row.i_A, row.Q_C, row.q_ref_m, row.v_cmd_V}) {
        if (!std::isfinite(x)) return "a loaded scenario ran to non-finite values";
      }
    }
    return "";
  });
}
