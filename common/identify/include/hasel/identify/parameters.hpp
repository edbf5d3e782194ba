// Which model numbers identification may estimate, and how (free/fixed, bounds, scaling).
//
// The unknowns are the 12 coefficients of eq. (33) (phi, theta, lambda for the vertical and the
// horizontal spring-damper) plus, optionally, r, A and eps_r. N (n_pouches) is an integer and
// stays fixed. The optimiser works on scaled unknowns z = theta / scale so that all columns of
// the Jacobian have comparable size (the raw values span 1e-3 m .. 1e3 N/m^2).
#pragma once

#include <array>
#include <limits>
#include <string>
#include <vector>

#include "hasel/model/params.hpp"

namespace hasel::identify {

enum class Param : int {
  kVPhi1 = 0, kVPhi0, kVTheta1, kVTheta0, kVLambda1, kVLambda0,
  kHPhi1, kHPhi0, kHTheta1, kHTheta0, kHLambda1, kHLambda0,
  kROhm, kAreaM2, kEpsR,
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
    case Param::kVPhi1: return p.v.phi1_m_per_kg;
    case Param::kVPhi0: return p.v.phi0_m;
    case Param::kVTheta1: return p.v.theta1_N_per_m2;
    case Param::kVTheta0: return p.v.theta0_N_per_m;
    case Param::kVLambda1: return p.v.lambda1_Ns_per_m2;
    case Param::kVLambda0: return p.v.lambda0_Ns_per_m;
    case Param::kHPhi1: return p.h.phi1_m_per_kg;
    case Param::kHPhi0: return p.h.phi0_m;
    case Param::kHTheta1: return p.h.theta1_N_per_m2;
    case Param::kHTheta0: return p.h.theta0_N_per_m;
    case Param::kHLambda1: return p.h.lambda1_Ns_per_m2;
    case Param::kHLambda0: return p.h.lambda0_Ns_per_m;
    case Param::kROhm: return p.r_ohm;
    case Param::kAreaM2: return p.A_m2;
    case Param::kEpsR: return p.eps_r;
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
  double typical = 1.0;  ///< scale used when the start value is (near) zero
};

using ParamSpecs = std::array<ParamSpec, kNumParams>;

/// Defaults: the 12 coefficients free, r, A, eps_r fixed. Physical bounds: stiffness and damping
/// offsets theta0, lambda0 >= 0 (passivity, R >= 0 in eq. 14), rest lengths 0 < phi0 < L_p,
/// 0 < A < L_p^2/4 (a diamond must exist, eq. 2), eps_r >= 1, r > 0.
ParamSpecs default_specs(const model::ModelParams& p);

/// The free parameters in order, with the scaling of the optimiser's unknowns.
class FreeSet {
 public:
  FreeSet(const ParamSpecs& specs, const model::ModelParams& start);

  int size() const { return static_cast<int>(ids_.size()); }
  const std::vector<Param>& ids() const { return ids_; }
  double scale(int k) const { return scale_[k]; }
  /// Scaled unknowns z of a parameter set.
  std::vector<double> to_z(const model::ModelParams& p) const;
  /// Writes z into a copy of `base`.
  model::ModelParams from_z(const model::ModelParams& base, const double* z) const;
  /// Bounds of z (scaled).
  double lower_z(int k) const;
  double upper_z(int k) const;

 private:
  std::vector<Param> ids_;
  std::vector<double> scale_;
  std::vector<ParamSpec> spec_;
};

}  // namespace hasel::identify
