#include "hasel/identify/parameters.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "hasel/model/capacitance.hpp"
#include "hasel/model/geometry.hpp"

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
  static const std::array<std::string, kNumParams> names{"v.phi1_m_per_kg",
                                                         "v.phi0_m",
                                                         "v.theta1_N_per_m2",
                                                         "v.theta0_N_per_m",
                                                         "v.lambda1_Ns_per_m2",
                                                         "v.lambda0_Ns_per_m",
                                                         "h.phi1_m_per_kg",
                                                         "h.phi0_m",
                                                         "h.theta1_N_per_m2",
                                                         "h.theta0_N_per_m",
                                                         "h.lambda1_Ns_per_m2",
                                                         "h.lambda0_Ns_per_m",
                                                         "r_ohm",
                                                         "A_m2",
                                                         "eps_r"};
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
    s[o + 0] = {true, -inf, inf, 0.01};     // phi1 [m/kg]
    s[o + 1] = {true, 0.0, p.L_p_m, 1e-3};  // phi0 [m]: a positive rest length
    s[o + 2] = {true, -inf, inf, 100.0};    // theta1 [N/m^2]
    s[o + 3] = {true, 0.0, inf, 10.0};      // theta0 [N/m]
    s[o + 4] = {true, -inf, inf, 10.0};     // lambda1 [N s/m^2]
    s[o + 5] = {true, 0.0, inf, 1.0};       // lambda0 [N s/m]
  }
  s[static_cast<int>(Param::kROhm)] = {false, 1e-3, inf, 1e4};
  const double area_max = p.kind == model::GeometryKind::kArc
                              ? p.L_p_m * p.L_p_m / 3.14159265358979323846
                              : p.L_p_m * p.L_p_m / 4.0;
  s[static_cast<int>(Param::kAreaM2)] = {false, 1e-12, 0.999 * area_max, 1e-5};
  s[static_cast<int>(Param::kEpsR)] = {false, 1.0, inf, 2.0};
  return s;
}

AdmissibleRange admissible_range(const model::ModelParams& p) {
  AdmissibleRange r;
  r.qu_max = model::full_zip_stroke(p);
  const auto g0 = model::pouch_geometry(p, 0.0);
  const auto g1 = model::pouch_geometry(p, r.qu_max);
  r.lv_min = std::min(g0.l_v, g1.l_v);
  r.lv_max = std::max(g0.l_v, g1.l_v);
  r.lh_min = std::min(g0.l_h, g1.l_h);
  r.lh_max = std::max(g0.l_h, g1.l_h);
  return r;
}

std::vector<std::string> admissibility_violations(const model::ModelParams& p) {
  std::vector<std::string> out;
  const AdmissibleRange r = admissible_range(p);
  auto num = [](double x) {
    std::ostringstream s;
    s.precision(4);
    s << x;
    return s.str();
  };
  for (int d = 0; d < 2; ++d) {
    const model::SpringDamper& s = d == 0 ? p.v : p.h;
    const char* j = d == 0 ? "v" : "h";
    for (double q : {0.0, r.qu_max}) {
      const double k = s.theta1_N_per_m2 * q + s.theta0_N_per_m;
      if (!(k > 0))
        out.push_back(std::string("k_") + j + "(q = " + num(q * 1e3) +
                      " mm per pouch) = " + num(k) + " N/m is not positive");
    }
    const double la = d == 0 ? r.lv_min : r.lh_min, lb = d == 0 ? r.lv_max : r.lh_max;
    for (double l : {la, lb}) {
      const double b = s.lambda1_Ns_per_m2 * l + s.lambda0_Ns_per_m;
      // Rounding of lambda1 l + lambda0 at an end where b = 0 exactly is not a violation.
      const double tol = 1e-12 * (std::abs(s.lambda1_Ns_per_m2 * l) + std::abs(s.lambda0_Ns_per_m));
      if (!(b >= -tol))
        out.push_back(std::string("b_") + j + "(l_" + j + " = " + num(l * 1e3) +
                      " mm) = " + num(b) + " N s/m is negative");
    }
  }
  // C(q) > 0: eps_r, w, t > 0 and ln(1 + x) >= 0 on the physical range; checked on a grid.
  for (int k = 0; k <= 20; ++k) {
    const double q = r.qu_max * k / 20.0;
    const auto g = model::pouch_geometry(p, q);
    const double C = model::pouch_capacitance(p, g).C;
    if (!(C > 0)) {
      out.push_back("C(q = " + num(q * 1e3) + " mm per pouch) = " + num(C) + " F is not positive");
      break;
    }
  }
  return out;
}

namespace {
double unknown_scale(double v, double typical) {
  return std::abs(v) > 1e-3 * typical ? std::abs(v) : typical;
}
}  // namespace

FreeSet::FreeSet(const ParamSpecs& specs, const model::ModelParams& start, bool admissible) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  for (Param id : all_params())
    if (specs[static_cast<std::size_t>(id)].free) ids_.push_back(id);
  const int n = static_cast<int>(ids_.size());
  A_ = Eigen::MatrixXd::Zero(n, n);
  names_.resize(static_cast<std::size_t>(n));
  scale_.assign(static_cast<std::size_t>(n), 1.0);
  lower_.assign(static_cast<std::size_t>(n), -inf);
  upper_.assign(static_cast<std::size_t>(n), inf);
  auto pos = [&](Param id) {
    const auto it = std::find(ids_.begin(), ids_.end(), id);
    return it == ids_.end() ? -1 : static_cast<int>(it - ids_.begin());
  };
  std::vector<int> done(static_cast<std::size_t>(n), 0);
  const AdmissibleRange r = admissible ? admissible_range(start) : AdmissibleRange{};
  auto num = [](double x) {
    std::ostringstream s;
    s.precision(4);
    s << x;
    return s.str();
  };
  auto user_bound_error = [&](Param id) {
    if (specs[static_cast<std::size_t>(id)].user_bound)
      throw std::invalid_argument(
          "--bound " + param_name(id) +
          ": stiffness and damping are parametrised by their values at the ends of the range "
          "(admissible by construction), so a bound on one coefficient cannot be applied; fix "
          "it, or switch the admissible parametrisation off");
  };
  if (admissible) {
    for (int d = 0; d < 2; ++d) {
      const int o = 6 * d;
      const char* j = d == 0 ? "v" : "h";
      const model::SpringDamper& sd = d == 0 ? start.v : start.h;
      // Stiffness k_j(q) = theta1 q + theta0 on q in [0, qu_max].
      {
        const Param p1 = static_cast<Param>(o + 2), p0 = static_cast<Param>(o + 3);
        const int i1 = pos(p1), i0 = pos(p0);
        const double qm = r.qu_max;
        if (i1 >= 0 && i0 >= 0) {
          user_bound_error(p1);
          user_bound_error(p0);
          const double u0 = sd.theta0_N_per_m, u1 = sd.theta0_N_per_m + sd.theta1_N_per_m2 * qm;
          const double typ = specs[static_cast<std::size_t>(p0)].typical;
          scale_[i0] = unknown_scale(u0, typ);
          scale_[i1] = unknown_scale(u1, typ);
          A_(i0, i0) = scale_[i0];
          A_(i1, i1) = scale_[i1] / qm;
          A_(i1, i0) = -scale_[i0] / qm;
          names_[i0] = std::string("k_") + j + "(q=0) [N/m]";
          names_[i1] = std::string("k_") + j + "(q=" + num(qm * 1e3) + " mm) [N/m]";
          lower_[i0] = lower_[i1] = kMinStiffness_N_per_m;
          done[i0] = done[i1] = 1;
        } else if (i0 >= 0) {  // theta0 free, theta1 fixed
          const auto& sp = specs[static_cast<std::size_t>(p0)];
          lower_[i0] =
              std::max(sp.lower, kMinStiffness_N_per_m - std::min(0.0, sd.theta1_N_per_m2 * qm));
          upper_[i0] = sp.upper;
        } else if (i1 >= 0) {  // theta1 free, theta0 fixed
          if (!(sd.theta0_N_per_m >= kMinStiffness_N_per_m))
            throw std::invalid_argument(param_name(p0) + " is fixed at " + num(sd.theta0_N_per_m) +
                                        " N/m: k_" + j + "(0) would not be positive");
          const auto& sp = specs[static_cast<std::size_t>(p1)];
          lower_[i1] = std::max(sp.lower, (kMinStiffness_N_per_m - sd.theta0_N_per_m) / qm);
          upper_[i1] = sp.upper;
        }
      }
      // Damping b_j(l) = lambda1 l + lambda0 on l in [la, lb].
      {
        const Param p1 = static_cast<Param>(o + 4), p0 = static_cast<Param>(o + 5);
        const int i1 = pos(p1), i0 = pos(p0);
        const double la = d == 0 ? r.lv_min : r.lh_min, lb = d == 0 ? r.lv_max : r.lh_max;
        if (i1 >= 0 && i0 >= 0) {
          user_bound_error(p1);
          user_bound_error(p0);
          const double ua = sd.lambda1_Ns_per_m2 * la + sd.lambda0_Ns_per_m;
          const double ub = sd.lambda1_Ns_per_m2 * lb + sd.lambda0_Ns_per_m;
          const double typ = specs[static_cast<std::size_t>(p0)].typical;
          scale_[i0] = unknown_scale(ua, typ);
          scale_[i1] = unknown_scale(ub, typ);
          // lambda1 = (ub - ua)/(lb - la), lambda0 = (ua lb - ub la)/(lb - la).
          const double dl = lb - la;
          A_(i1, i1) = scale_[i1] / dl;
          A_(i1, i0) = -scale_[i0] / dl;
          A_(i0, i0) = scale_[i0] * lb / dl;
          A_(i0, i1) = -scale_[i1] * la / dl;
          names_[i0] = std::string("b_") + j + "(l_" + j + "=" + num(la * 1e3) + " mm) [N s/m]";
          names_[i1] = std::string("b_") + j + "(l_" + j + "=" + num(lb * 1e3) + " mm) [N s/m]";
          lower_[i0] = lower_[i1] = 0.0;
          done[i0] = done[i1] = 1;
        } else if (i0 >= 0) {
          const auto& sp = specs[static_cast<std::size_t>(p0)];
          lower_[i0] =
              std::max(sp.lower, -std::min(sd.lambda1_Ns_per_m2 * la, sd.lambda1_Ns_per_m2 * lb));
          upper_[i0] = sp.upper;
        } else if (i1 >= 0) {
          const auto& sp = specs[static_cast<std::size_t>(p1)];
          lower_[i1] = std::max({sp.lower, -sd.lambda0_Ns_per_m / la, -sd.lambda0_Ns_per_m / lb});
          upper_[i1] = sp.upper;
        }
      }
    }
  }
  for (int k = 0; k < n; ++k) {
    if (done[k]) continue;
    const Param id = ids_[static_cast<std::size_t>(k)];
    const ParamSpec& sp = specs[static_cast<std::size_t>(id)];
    scale_[k] = unknown_scale(param_ref(start, id), sp.typical);
    A_(k, k) = scale_[k];
    names_[k] = param_name(id);
    if (!std::isfinite(lower_[k])) lower_[k] = sp.lower;
    if (!std::isfinite(upper_[k])) upper_[k] = sp.upper;
    // (pair members with one side fixed already carry the combined bound)
    lower_[k] = std::max(lower_[k], sp.lower);
    upper_[k] = std::min(upper_[k], sp.upper);
  }
  // lower_/upper_ are bounds on the physical unknown u = scale z.
}

std::vector<double> FreeSet::to_z(const model::ModelParams& p) const {
  const int n = size();
  Eigen::VectorXd th(n);
  for (int k = 0; k < n; ++k) th(k) = param_ref(p, ids_[static_cast<std::size_t>(k)]);
  const Eigen::VectorXd z = A_.partialPivLu().solve(th);
  return std::vector<double>(z.data(), z.data() + n);
}

std::string FreeSet::bound_text(int k, bool lower) const {
  std::ostringstream s;
  s.precision(4);
  s << names_[static_cast<std::size_t>(k)] << (lower ? " >= " : " <= ")
    << (lower ? lower_[static_cast<std::size_t>(k)] : upper_[static_cast<std::size_t>(k)]);
  return s.str();
}

}  // namespace hasel::identify
