#include "hasel/control/config_files.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>

#include "hasel/model/model_file.hpp"

namespace hasel::control {
namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& source, const std::string& key, const std::string& what) {
  throw ConfigFileError(source + ": " + key + ": " + what);
}

/// Reads keys of one object with validation, and rejects unknown keys (typos in unit suffixes
/// would otherwise silently fall back to defaults).
class Reader {
 public:
  Reader(const json& j, std::string source, std::string prefix)
      : j_(j), src_(std::move(source)), pre_(std::move(prefix)) {
    if (!j_.is_object()) fail(src_, pre_.empty() ? "(top level)" : pre_, "must be an object");
  }
  std::string key(const std::string& k) const { return pre_.empty() ? k : pre_ + "." + k; }
  bool has(const std::string& k) {
    seen_.insert(k);
    return j_.contains(k);
  }
  double num(const std::string& k, double dflt, double lo = -INFINITY, double hi = INFINITY,
             bool required = false) {
    if (!has(k)) {
      if (required) fail(src_, key(k), "missing");
      return dflt;
    }
    const auto& v = j_.at(k);
    if (!v.is_number()) fail(src_, key(k), "must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) fail(src_, key(k), "must be finite");
    if (x < lo || x > hi)
      fail(src_, key(k), "out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return x;
  }
  bool boolean(const std::string& k, bool dflt) {
    if (!has(k)) return dflt;
    if (!j_.at(k).is_boolean()) fail(src_, key(k), "must be true or false");
    return j_.at(k).get<bool>();
  }
  std::string str(const std::string& k, const std::string& dflt,
                  const std::vector<std::string>& allowed = {}) {
    if (!has(k)) return dflt;
    if (!j_.at(k).is_string()) fail(src_, key(k), "must be a string");
    const auto s = j_.at(k).get<std::string>();
    if (!allowed.empty() && std::find(allowed.begin(), allowed.end(), s) == allowed.end()) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      fail(src_, key(k), "'" + s + "' is not one of: " + list);
    }
    return s;
  }
  Reader sub(const std::string& k) {
    seen_.insert(k);
    return Reader(j_.at(k), src_, key(k));
  }
  const json& raw(const std::string& k) {
    seen_.insert(k);
    return j_.at(k);
  }
  void no_unknown() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) fail(src_, key(it.key()), "unknown key");
  }

 private:
  const json& j_;
  std::string src_, pre_;
  std::set<std::string> seen_;
};

json read_json(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigFileError(path + ": cannot open");
  try {
    return json::parse(in);
  } catch (const json::parse_error& e) {
    throw ConfigFileError(path + ": not valid JSON: " + e.what());
  } catch (const json::out_of_range& e) {  // a number beyond double, e.g. 1e309
    throw ConfigFileError(path + ": not valid JSON: " + e.what());
  }
}

}  // namespace

ControllerFile parse_controller(const json& j, const std::string& source) {
  ControllerFile f;
  f.source = source;
  Reader r(j, source, "");
  const auto schema = r.str("schema", "");
  if (schema != "hasel-controller/1") fail(source, "schema", "must be \"hasel-controller/1\"");
  auto& c = f.controller;
  c.name = r.str("name", std::filesystem::path(source).stem().string());
  f.description = r.str("description", "");
  c.nominal_mass_kg = r.num("nominal_load_mass_kg", 0.2, 1e-4, 100, true);
  c.period_s = r.num("period_s", 1e-3, 1e-6, 1.0);
  if (!r.has("gains")) fail(source, "gains", "missing");
  {
    Reader g = r.sub("gains");
    auto& k = c.gains;
    k.kp_N_per_m = g.num("kp_N_per_m", 0, 0, 1e12, true);
    k.alpha1_A_per_N = g.num("alpha1_A_per_N", 0, 0, 1e12, true);
    k.alpha2_C_per_m = g.num("alpha2_C_per_m", 0, 0, 1e12, true);
    k.kQ_per_F = g.num("kQ_per_F", 0, 0, 1e15, true);
    k.Ki_ohm_per_F = g.num("Ki_ohm_per_F", 0, 0, 1e18);
    g.no_unknown();
  }
  if (r.has("integral_action")) {
    Reader ia = r.sub("integral_action");
    c.integral_action = ia.boolean("enabled", true);
    const auto form = ia.str("form", "corrected", {"corrected", "as_printed"});
    c.integral_form = form == "corrected" ? IntegralForm::kCorrected : IntegralForm::kAsPrinted;
    ia.no_unknown();
    if (c.integral_action && !(c.gains.Ki_ohm_per_F > 0))
      fail(source, "gains.Ki_ohm_per_F", "must be > 0 when integral_action.enabled");
  }
  if (r.has("feedforward")) {
    Reader ff = r.sub("feedforward");
    c.feedforward = ff.boolean("enabled", true);
    c.feedforward_lead_s = ff.num("lead_s", 0.0, 0.0, 0.1);
    c.reference_velocity = ff.boolean("reference_velocity", c.feedforward);
    ff.no_unknown();
  }
  if (r.has("limits")) {
    Reader l = r.sub("limits");
    c.v_min_V = l.num("v_min_V", 0.0, 0.0, 1e5);
    c.v_max_V = l.num("v_max_V", 10000.0, 0.0, 1e5);
    l.no_unknown();
    if (!(c.v_max_V > c.v_min_V)) fail(source, "limits.v_max_V", "must exceed limits.v_min_V");
  }
  if (r.has("estimator")) {
    Reader e = r.sub("estimator");
    auto& s = f.estimator;
    const auto mom = e.str("momentum", "kalman", {"kalman", "differentiator"});
    s.momentum = mom == "kalman" ? MomentumMode::kKalman : MomentumMode::kDifferentiator;
    s.kalman.q_noise_m = e.num("q_noise_m", s.kalman.q_noise_m, 1e-12, 1e-2);
    s.kalman.jerk_psd = e.num("jerk_psd", s.kalman.jerk_psd, 0, 1e12);
    s.kalman.accel_psd = e.num("accel_psd", s.kalman.accel_psd, 0, 1e12);
    s.kalman.use_model = e.boolean("use_model", s.kalman.use_model);
    s.differentiator_Hz = e.num("differentiator_Hz", s.differentiator_Hz, 0.1, 1e4);
    const auto ch = e.str("charge", "capacitance", {"capacitance", "current_integration"});
    s.charge = ch == "capacitance" ? ChargeMode::kCapacitance : ChargeMode::kCurrentIntegration;
    s.charge_correction_Hz = e.num("charge_correction_Hz", s.charge_correction_Hz, 0, 1e4);
    e.no_unknown();
  }
  r.no_unknown();
  return f;
}

ControllerFile load_controller_file(const std::string& path) {
  return parse_controller(read_json(path), path);
}

json to_json(const ControllerFile& f) {
  const auto& c = f.controller;
  const auto& e = f.estimator;
  json j = {
      {"schema", "hasel-controller/1"},
      {"name", c.name},
      {"description", f.description},
      {"nominal_load_mass_kg", c.nominal_mass_kg},
      {"period_s", c.period_s},
      {"gains",
       {{"kp_N_per_m", c.gains.kp_N_per_m},
        {"alpha1_A_per_N", c.gains.alpha1_A_per_N},
        {"alpha2_C_per_m", c.gains.alpha2_C_per_m},
        {"kQ_per_F", c.gains.kQ_per_F},
        {"Ki_ohm_per_F", c.gains.Ki_ohm_per_F}}},
      {"integral_action",
       {{"enabled", c.integral_action},
        {"form", c.integral_form == IntegralForm::kCorrected ? "corrected" : "as_printed"}}},
      {"feedforward",
       {{"enabled", c.feedforward},
        {"reference_velocity", c.reference_velocity},
        {"lead_s", c.feedforward_lead_s}}},
      {"limits", {{"v_min_V", c.v_min_V}, {"v_max_V", c.v_max_V}}},
      {"estimator",
       {{"momentum", e.momentum == MomentumMode::kKalman ? "kalman" : "differentiator"},
        {"q_noise_m", e.kalman.q_noise_m},
        {"jerk_psd", e.kalman.jerk_psd},
        {"accel_psd", e.kalman.accel_psd},
        {"use_model", e.kalman.use_model},
        {"differentiator_Hz", e.differentiator_Hz},
        {"charge", e.charge == ChargeMode::kCapacitance ? "capacitance" : "current_integration"},
        {"charge_correction_Hz", e.charge_correction_Hz}}}};
  // Only the enabled IA makes Ki mandatory; keep files that do not use it valid.
  if (!c.integral_action && !(c.gains.Ki_ohm_per_F > 0)) j["gains"]["Ki_ohm_per_F"] = 0.0;
  return j;
}

void save_controller_file(const ControllerFile& c, const std::string& path) {
  const json j = to_json(c);
  parse_controller(j, path);  // never write a file we would refuse to read
  const auto dir = std::filesystem::path(path).parent_path();
  if (!dir.empty()) std::filesystem::create_directories(dir);
  std::ofstream out(path);
  if (!out) throw ConfigFileError(path + ": cannot write");
  out << j.dump(2) << "\n";
}

ScenarioFile parse_scenario(const json& j, const std::string& source, const std::string& base_dir) {
  ScenarioFile f;
  f.source = source;
  Reader r(j, source, "");
  if (r.str("schema", "") != "hasel-scenario/1")
    fail(source, "schema", "must be \"hasel-scenario/1\"");
  auto& c = f.config;
  c.name = r.str("name", std::filesystem::path(source).stem().string());
  f.description = r.str("description", "");
  c.start_m = r.num("start_m", 0.0, 0.0, 0.05);
  c.duration_s = r.num("duration_s", 0.0, 0.0, 3600);
  c.period_s = r.num("control_period_s", 1e-3, 1e-5, 0.1);
  c.controller.period_s = c.period_s;
  if (!r.has("reference")) fail(source, "reference", "missing");
  try {
    c.reference = parse_trajectory(r.raw("reference"), c.start_m, source);
  } catch (const std::invalid_argument& e) {
    throw ConfigFileError(e.what());
  }
  if (r.has("plant")) {
    Reader p = r.sub("plant");
    c.plant.load_mass_kg = p.num("load_mass_kg", 0.2, 1e-4, 100);
    c.plant.mass_scale = p.num("mass_scale", 1.0, 0.1, 10);
    c.plant.stiffness_scale = p.num("stiffness_scale", 1.0, 0.1, 10);
    c.plant.rtol = p.num("rtol", 1e-6, 1e-12, 1e-3);
    const auto mf = p.str("model_file", "");
    p.no_unknown();
    if (!mf.empty()) {
      const auto path = std::filesystem::path(base_dir) / mf;
      try {
        const auto file = model::load_model_file(path.string());
        c.plant.params = file.params;
        c.plant.effects = model::parse_effects(file.effects, path.string());
      } catch (const std::exception& e) {
        fail(source, "plant.model_file", e.what());
      }
      c.controller_model = c.plant.params;
    }
  }
  if (r.has("load_changes")) {
    const auto& arr = r.raw("load_changes");
    if (!arr.is_array()) fail(source, "load_changes", "must be an array");
    double last = -1;
    for (std::size_t i = 0; i < arr.size(); ++i) {
      Reader l(arr[i], source, "load_changes[" + std::to_string(i) + "]");
      sim::LoadChange lc{l.num("t_s", 0, 0, 3600, true), l.num("load_mass_kg", 0, 1e-4, 100, true)};
      l.no_unknown();
      if (lc.t_s < last) fail(source, l.key("t_s"), "load changes must be in time order");
      last = lc.t_s;
      c.plant.load_changes.push_back(lc);
    }
  }
  if (r.has("sensors")) {
    Reader s = r.sub("sensors");
    auto& x = c.sensors;
    x.q_noise_m = s.num("q_noise_m", x.q_noise_m, 0, 1e-3);
    x.q_quant_m = s.num("q_quant_m", x.q_quant_m, 0, 1e-3);
    x.i_noise_A = s.num("i_noise_A", x.i_noise_A, 0, 1e-2);
    x.i_quant_A = s.num("i_quant_A", x.i_quant_A, 0, 1e-2);
    x.i_offset_A = s.num("i_offset_A", x.i_offset_A, -1e-2, 1e-2);
    x.v_noise_V = s.num("v_noise_V", x.v_noise_V, 0, 1e3);
    x.v_quant_V = s.num("v_quant_V", x.v_quant_V, 0, 1e3);
    x.seed = static_cast<unsigned>(s.num("seed", x.seed, 0, 4e9));
    s.no_unknown();
  }
  if (r.has("amplifier")) {
    Reader a = r.sub("amplifier");
    auto& x = c.amplifier;
    x.gain_V_per_V = a.num("gain_V_per_V", x.gain_V_per_V, 1e-3, 1e6);
    x.v_min_V = a.num("v_min_V", x.v_min_V, 0, 1e5);
    x.v_max_V = a.num("v_max_V", x.v_max_V, 0, 1e5);
    x.i_max_A = a.num("i_max_A", x.i_max_A, 1e-6, 10);
    a.no_unknown();
    if (!(x.v_max_V > x.v_min_V)) fail(source, "amplifier.v_max_V", "must exceed v_min_V");
  }
  if (r.has("metrics")) {
    Reader m = r.sub("metrics");
    auto& x = c.metrics;
    x.plateau_settle_s = m.num("plateau_settle_s", x.plateau_settle_s, 0, 100);
    x.band = m.num("band", x.band, 0, 1);
    x.band_floor_m = m.num("band_floor_m", x.band_floor_m, 0, 1e-2);
    x.sine_skip_periods = m.num("sine_skip_periods", x.sine_skip_periods, 0, 100);
    x.track_start_s = m.num("track_start_s", x.track_start_s, -1, 3600);
    x.ss_window_s = m.num("ss_window_s", x.ss_window_s, 0, 100);
    m.no_unknown();
  }
  if (r.has("controllers")) {
    const auto& arr = r.raw("controllers");
    if (!arr.is_array()) fail(source, "controllers", "must be an array of file names");
    for (const auto& x : arr) {
      if (!x.is_string()) fail(source, "controllers", "must be an array of file names");
      f.controllers.push_back(x.get<std::string>());
    }
  }
  r.no_unknown();
  return f;
}

ScenarioFile load_scenario_file(const std::string& path) {
  return parse_scenario(read_json(path), path, std::filesystem::path(path).parent_path().string());
}

ClosedLoopConfig with_controller(ClosedLoopConfig cfg, const ControllerFile& c) {
  const double period = cfg.period_s;
  cfg.controller = c.controller;
  cfg.estimator = c.estimator;
  // The scenario's control period rules (it is the rig's sample rate).
  cfg.controller.period_s = period;
  // The amplifier's range bounds the controller's limits.
  cfg.controller.v_max_V = std::min(cfg.controller.v_max_V, cfg.amplifier.v_max_V);
  cfg.controller.v_min_V = std::max(cfg.controller.v_min_V, cfg.amplifier.v_min_V);
  return cfg;
}

}  // namespace hasel::control
