#include "hasel/identify/parameters.hpp"

#include <cmath>
#include <stdexcept>

namespace hasel::identify {

const std::array<Param, kNumParams>& all_params() {
  static const std::array<Param, kNumParams> k = [] {
    std::array<Param, kNumParams> a{};
    for (int i = 0; i < kNumParams; ++i) a[static_cast<std::size_t>(i)] = static_cast<Param>(i);
    return a;
  }();
  return k;
}

const std::string& param_name(Param p) {
  static const std::array<std::string, kNumParams> names{
      "v.phi1_m_per_kg",   "v.phi0_m",          "v.theta1_N_per_m2", "v.theta0_N_per_m",
      "v.lambda1_Ns_per_m2", "v.lambda0_Ns_per_m", "h.phi1_m_per_kg",   "h.phi0_m",
      "h.theta1_N_per_m2", "h.theta0_N_per_m",  "h.lambda1_Ns_per_m2", "h.lambda0_Ns_per_m",
      "r_ohm",             "A_m2",              "eps_r"};
  return names[static_cast<std::size_t>(p)];
}

Param parse_param(const std::string& name) {
  for (Param p : all_params()) {
    const std::string& full = param_name(p);
    if (name == full) return p;
    // Short form: the full name up to its unit suffix ("v.phi1", "r", "A").
    const auto us = full.find('_', full.find('.') == std::string::npos ? 0 : full.find('.'));
    if (full != "eps_r" && us != std::string::npos && name == full.substr(0, us)) return p;
  }
  std::string all;
  for (Param p : all_params()) all += (all.empty() ? "" : ", ") + param_name(p);
  throw std::invalid_argument("unknown parameter '" + name + "' (valid: " + all + ")");
}

ParamSpecs default_specs(const model::ModelParams& p) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  ParamSpecs s{};
  for (int d = 0; d < 2; ++d) {
    const int o = 6 * d;
    s[o + 0] = {true, -inf, inf, 0.01};         // phi1 [m/kg]
    s[o + 1] = {true, 0.0, p.L_p_m, 1e-3};      // phi0 [m]: a positive rest length
    s[o + 2] = {true, -inf, inf, 100.0};        // theta1 [N/m^2]
    s[o + 3] = {true, 0.0, inf, 10.0};          // theta0 [N/m]
    s[o + 4] = {true, -inf, inf, 10.0};         // lambda1 [N s/m^2]
    s[o + 5] = {true, 0.0, inf, 1.0};           // lambda0 [N s/m]
  }
  s[static_cast<int>(Param::kROhm)] = {false, 1e-3, inf, 1e4};
  s[static_cast<int>(Param::kAreaM2)] = {false, 1e-12, 0.999 * p.L_p_m * p.L_p_m / 4.0, 1e-5};
  s[static_cast<int>(Param::kEpsR)] = {false, 1.0, inf, 2.0};
  return s;
}

FreeSet::FreeSet(const ParamSpecs& specs, const model::ModelParams& start) {
  for (Param id : all_params()) {
    const ParamSpec& sp = specs[static_cast<std::size_t>(id)];
    if (!sp.free) continue;
    const double v = param_ref(start, id);
    ids_.push_back(id);
    spec_.push_back(sp);
    // Scale by the start value unless it is tiny compared with the typical size.
    scale_.push_back(std::abs(v) > 1e-3 * sp.typical ? std::abs(v) : sp.typical);
  }
}

std::vector<double> FreeSet::to_z(const model::ModelParams& p) const {
  std::vector<double> z(ids_.size());
  for (std::size_t k = 0; k < ids_.size(); ++k) z[k] = param_ref(p, ids_[k]) / scale_[k];
  return z;
}

model::ModelParams FreeSet::from_z(const model::ModelParams& base, const double* z) const {
  model::ModelParams p = base;
  for (std::size_t k = 0; k < ids_.size(); ++k) param_ref(p, ids_[k]) = z[k] * scale_[k];
  return p;
}

double FreeSet::lower_z(int k) const { return spec_[k].lower / scale_[k]; }
double FreeSet::upper_z(int k) const { return spec_[k].upper / scale_[k]; }

}  // namespace hasel::identify
