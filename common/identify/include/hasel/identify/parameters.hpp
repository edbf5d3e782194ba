// Which model numbers identification may estimate, and how (free/fixed, bounds, scaling).
//
// The unknowns are the 12 coefficients of eq. (33) (phi, theta, lambda for the vertical and the
// horizontal spring-damper) plus, optionally, r, A and eps_r. N (n_pouches) is an integer and
// stays fixed. The optimiser works on scaled unknowns z = theta / scale so that all columns of
// the Jacobian have comparable size (the raw values span 1e-3 m .. 1e3 N/m^2).
#pragma once

#include <Eigen/Dense>
#include <array>
#include <limits>
#include <string>
#include <vector>

#include "hasel/model/params.hpp"

namespace hasel::identify {

enum class Param : int {
  kVPhi1 = 0,
  kVPhi0,
  kVTheta1,
  kVTheta0,
  kVLambda1,
  kVLambda0,
  kHPhi1,
  kHPhi0,
  kHTheta1,
  kHTheta0,
  kHLambda1,
  kHLambda0,
  kROhm,
  kAreaM2,
  kEpsR,
};
constexpr int kNumParams = 15;
constexpr int kNumCoefficients = 12;  ///< eq. (33): the first 12 of Param

/// Name as in the model file ("v.phi1_m_per_kg", ..., "r_ohm", "A_m2", "eps_r").
const std::string& param_name(Param p);
/// Parses a full name or an unambiguous short form ("v.phi1", "h.lambda0", "r", "A", "eps_r").
/// Throws std::invalid_argument listing the valid names.
Param parse_param(const std::string& name);
/// All parameters in order.
const std::array<Param, kNumParams>& all_params();

/// Reference to one number of a parameter set (any scalar type).
template <typename T>
T& param_ref(model::ModelParamsT<T>& p, Param id) {
  switch (id) {
    case Param::kVPhi1:
      return p.v.phi1_m_per_kg;
    case Param::kVPhi0:
      return p.v.phi0_m;
    case Param::kVTheta1:
      return p.v.theta1_N_per_m2;
    case Param::kVTheta0:
      return p.v.theta0_N_per_m;
    case Param::kVLambda1:
      return p.v.lambda1_Ns_per_m2;
    case Param::kVLambda0:
      return p.v.lambda0_Ns_per_m;
    case Param::kHPhi1:
      return p.h.phi1_m_per_kg;
    case Param::kHPhi0:
      return p.h.phi0_m;
    case Param::kHTheta1:
      return p.h.theta1_N_per_m2;
    case Param::kHTheta0:
      return p.h.theta0_N_per_m;
    case Param::kHLambda1:
      return p.h.lambda1_Ns_per_m2;
    case Param::kHLambda0:
      return p.h.lambda0_Ns_per_m;
    case Param::kROhm:
      return p.r_ohm;
    case Param::kAreaM2:
      return p.A_m2;
    case Param::kEpsR:
      return p.eps_r;
  }
  return p.r_ohm;  // unreachable
}
template <typename T>
const T& param_ref(const model::ModelParamsT<T>& p, Param id) {
  return param_ref(const_cast<model::ModelParamsT<T>&>(p), id);
}

/// How one parameter is treated.
struct ParamSpec {
  bool free = false;
  double lower = -std::numeric_limits<double>::infinity();  ///< SI, inclusive
  double upper = std::numeric_limits<double>::infinity();
  double typical = 1.0;     ///< scale used when the start value is (near) zero
  bool user_bound = false;  ///< bounds set by the user (--bound), not the defaults
};

using ParamSpecs = std::array<ParamSpec, kNumParams>;

/// Defaults: the 12 coefficients free, r, A, eps_r fixed. Physical bounds: stiffness and damping
/// offsets theta0, lambda0 >= 0 (passivity, R >= 0 in eq. 14), rest lengths 0 < phi0 < L_p,
/// 0 < A < L_p^2/4 (a diamond must exist, eq. 2), eps_r >= 1, r > 0.
ParamSpecs default_specs(const model::ModelParams& p);

/// Smallest stiffness the admissible parametrisation allows at either end of the range [N/m].
constexpr double kMinStiffness_N_per_m = 1e-3;

/// The range over which a fitted model must be admissible: one pouch's stroke from the rest
/// stop to full zip, and the diagonals l_v, l_h over that stroke (geometry.hpp).
struct AdmissibleRange {
  double qu_max = 0;              ///< full-zip stroke of one pouch [m]
  double lv_min = 0, lv_max = 0;  ///< l_v over [0, qu_max] [m]
  double lh_min = 0, lh_max = 0;  ///< l_h over [0, qu_max] [m]
};
AdmissibleRange admissible_range(const model::ModelParams& p);

/// Where a parameter set is not admissible: k_j(q) <= 0 or b_j(l_j) < 0 somewhere on the
/// range, or C(q) <= 0. Empty when admissible. Checks both ends (the coefficients are linear).
std::vector<std::string> admissibility_violations(const model::ModelParams& p);

/// The optimiser's unknowns and their map to the free parameters.
///
/// By default (admissible = true) a stiffness pair (theta1, theta0) whose members are both free
/// is estimated as k_j at the two ends of the stroke range, k_j(0) and k_j(qu_max), each
/// >= kMinStiffness_N_per_m, and a damping pair (lambda1, lambda0) as b_j at the two ends of
/// the l_j range, each >= 0. k_j and b_j are linear (eq. 33), so the end values bound them on the
/// whole range: an estimate with negative stiffness or damping cannot be represented. A pair with
/// one member fixed gets the equivalent box bound on the free member. theta = A z, z scaled to
/// O(1) (z = u / scale with u the physical unknown).
class FreeSet {
 public:
  /// Throws std::invalid_argument when a user bound is set on a member of a reparametrised
  /// pair (it cannot be expressed as a box bound on the end values) or when a fixed member
  /// makes the constraint infeasible.
  FreeSet(const ParamSpecs& specs, const model::ModelParams& start, bool admissible = true);

  int size() const { return static_cast<int>(ids_.size()); }
  /// Free parameters (same count as unknowns; the map between them is A).
  const std::vector<Param>& ids() const { return ids_; }
  /// Name of unknown k ("k_v(q=0) [N/m]", or the parameter name).
  const std::string& unknown_name(int k) const { return names_[static_cast<std::size_t>(k)]; }
  double scale(int k) const { return scale_[static_cast<std::size_t>(k)]; }
  /// d theta_free / d z (n x n).
  const Eigen::MatrixXd& A() const { return A_; }
  /// Scaled unknowns z of a parameter set.
  std::vector<double> to_z(const model::ModelParams& p) const;
  /// Writes z into a copy of `base`.
  model::ModelParams from_z(const model::ModelParams& base, const double* z) const {
    return from_z_t<double>(base, z);
  }
  /// Same for any scalar (Jets): theta_free = A z.
  template <typename T>
  model::ModelParamsT<T> from_z_t(const model::ModelParamsT<T>& base, const T* z) const {
    model::ModelParamsT<T> p = base;
    const int n = size();
    for (int i = 0; i < n; ++i) {
      T x = T(0);
      for (int j = 0; j < n; ++j)
        if (A_(i, j) != 0.0) x += T(A_(i, j)) * z[j];
      param_ref(p, ids_[static_cast<std::size_t>(i)]) = x;
    }
    return p;
  }
  /// Bounds of z (scaled).
  double lower_z(int k) const { return lower_[static_cast<std::size_t>(k)] / scale(k); }
  double upper_z(int k) const { return upper_[static_cast<std::size_t>(k)] / scale(k); }
  /// Bound of unknown k as text ("k_v(q=23.8 mm) >= 0.001 N/m"), for active-constraint reports.
  std::string bound_text(int k, bool lower) const;

 private:
  std::vector<Param> ids_;
  std::vector<std::string> names_;
  std::vector<double> scale_, lower_, upper_;
  Eigen::MatrixXd A_;
};

}  // namespace hasel::identify
