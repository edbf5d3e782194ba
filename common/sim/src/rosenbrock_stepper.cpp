// Rodas4 as the simulator's integrator (SimOptions::integrator = kRodas4): the plant tick.
//
// Rodas4 (Hairer & Wanner, Solving ODEs II, IV.7: six stages, order 4 with an embedded order
// 3 solution, L-stable and stiffly accurate) is a Rosenbrock method: each stage is one linear
// solve with W = I/(h gamma) - J, J the exact Jacobian (here automatic differentiation: Jets
// through the same templated right-hand side), and the input's time derivative enters as
// h d_i df/dV V'(t). No Newton iteration, no history: a step depends on (t, y, h) alone, so
// a restart at every kink of the input costs nothing beyond the small steps the electrical
// transient needs, and L-stability damps the port's fast mode (r C = 0.2..6 us) at steps
// sized to the mechanics (up to a full 1 ms tick).
//
// Why not CVODE for the tick: the plant's input kinks at every tick (the amplifier's slew
// ramp, control::AmplifierModel::drive), and CVODE's restart (order 1, an initial step
// estimate, error-test failures at order 2-3) took ~120 steps per 1 ms tick in the loop.
//
// Structure used:
//  - the energy integrals (and the delivered charge) are quadratures: their columns of J are
//    zero, so W's LU is that of the 3 x 3 (6 x 6 with effects) dynamic block, and the
//    quadratures follow from x_q = (b_q + J_qd x_d) h gamma;
//  - the q-dependent terms come from detail::StrokeTable (cubic Hermite, ~1e-10 relative)
//    instead of the iterative geometry solve;
//  - after a kink the first step is rodas_kink_factor / |dQdot/dQ| (a multiple of the electrical
//    time constant, read from J), then the error control grows it by up to 6x per step.
// Contacts: the stop and release conditions of the CVODE path (f_root there) are checked
// after every accepted step; a sign change is located by regula falsi (Illinois) on the
// length of a step from the step's start, and handed to the same process_root.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "simulator_impl.hpp"

namespace hasel::sim {

using namespace detail;

namespace {

// Rodas4 coefficients (Hairer & Wanner's RODAS, "COEFFICIENTS OF RODAS4"; W = I/(h gamma) - J).
constexpr double kGamma = 0.25;
constexpr double kC2 = 0.386, kC3 = 0.21, kC4 = 0.63;
constexpr double kD1 = 0.25, kD2 = -0.1043, kD3 = 0.1035, kD4 = -0.03620000000000023;
constexpr double kA21 = 1.544, kA31 = 0.9466785280815826, kA32 = 0.2557011698983284,
                 kA41 = 3.314825187068521, kA42 = 2.896124015972201, kA43 = 0.9986419139977817,
                 kA51 = 1.221224509226641, kA52 = 6.019134481288629, kA53 = 12.53708332932087,
                 kA54 = -0.6878860361058950;
constexpr double kC21 = -5.6688, kC31 = -2.430093356833875, kC32 = -0.2063599157091915,
                 kC41 = -0.1073529058151375, kC42 = -9.594562251023355, kC43 = -20.47028614809616,
                 kC51 = 7.496443313967647, kC52 = -10.24680431464352, kC53 = -33.99990352819905,
                 kC54 = 11.70890893206160, kC61 = 8.083246795921522, kC62 = -7.981132988064893,
                 kC63 = -31.52159432874371, kC64 = 16.31930543123136, kC65 = -6.058818238834054;

// Step size control (Hairer's defaults): h_new / h in [1/5, 6], safety 0.9.
constexpr double kSafety = 0.9, kMinFactor = 0.2, kMaxFactor = 6.0;
// The energy tests (SimOptions::rodas_energy_rtol, rodas_balance_rtol): each energy integral
// and the step's energy balance (15) against the step's energy throughput. The balance term
// is the error estimate's change of H, grad H . err (eq. 15's co-energies), minus its change
// of the balance's integrals; the errors of all steps then add up to ~rodas_balance_rtol of
// int |V i| dt. The per-integral test alone left (15) open by 1e-5..4e-5 of int |V i| dt on
// inputs with ideal voltage jumps (tests/sim test_sim_fuzz): the state's error in the jump's
// transient moves H by V_C dQ, which no quadrature sees.

/// The stepper (Impl: Simulator::Impl) for a state of NS components of which ND are dynamic (the
/// rest quadratures). W^{-1} of the dynamic block: the explicit inverse for 3 x 3 (Eigen's cofactor
/// formula; W is diagonally dominant at small steps and J-dominated at large ones, where the
/// nominal block is well conditioned), partial-pivoting LU otherwise.
template <int ND>
struct BlockFactor {
  using Mat = Eigen::Matrix<double, ND, ND>;
  explicit BlockFactor(const Mat& w) : lu(w) {}
  bool ok() const { return (lu.matrixLU().diagonal().array() != 0.0).all(); }
  Eigen::Matrix<double, ND, 1> solve(const Eigen::Matrix<double, ND, 1>& b) const {
    return lu.solve(b);
  }
  Eigen::PartialPivLU<Mat> lu;
};
template <>
struct BlockFactor<3> {
  using Mat = Eigen::Matrix3d;
  explicit BlockFactor(const Mat& w) { w.computeInverseAndDetWithCheck(inv, det, invertible, 0.0); }
  bool ok() const { return invertible && inv.allFinite(); }
  Eigen::Vector3d solve(const Eigen::Vector3d& b) const { return inv * b; }
  Mat inv;
  double det = 0;
  bool invertible = false;
};

template <int NS, int ND, typename Impl>
class Rodas4 {
 public:
  using Factor = BlockFactor<ND>;
  using Vec = Eigen::Matrix<double, NS, 1>;
  using JetR = ceres::Jet<double, ND + 1>;  // the dynamic states and V

  Rodas4(Impl& s, const std::array<int, ND>& dyn) : s_(s), dyn_(dyn) {
    std::array<bool, NS> is_dyn{};
    for (int k : dyn_) is_dyn[static_cast<std::size_t>(k)] = true;
    int j = 0;
    for (int k = 0; k < NS; ++k)
      if (!is_dyn[static_cast<std::size_t>(k)]) quad_[static_cast<std::size_t>(j++)] = k;
    ej_ = s.effects.template map<JetR>([](double x) { return JetR(x); });
  }

  /// Integrates to t_end (the simulator's t, y and mode are updated).
  void advance(double t_end) {
    long steps_this_call = 0;
    int guard = 0;
    while (s_.t < t_end) {
      if (s_.needs_init) {
        if (!s_.mode_decided) s_.settle_contact();
        s_.mode_decided = false;
        s_.needs_init = false;
        s_.rodas_kink = true;
      }
      const double knot =
          s_.held ? std::numeric_limits<double>::infinity() : s_.input.next_knot_after(s_.t);
      const double tout = std::min(t_end, knot);
      piece_end_ = tout;
      if (++steps_this_call > s_.options.max_steps_per_call)
        throw SimulatorError("Rodas4: more than " + std::to_string(s_.options.max_steps_per_call) +
                             " steps before t = " + std::to_string(t_end) +
                             " s (SimOptions::max_steps_per_call)");
      if (Impl::is_sliver(s_.t, tout)) {  // a piece too short to step on
        s_.sliver_step(tout);
        if (s_.t == knot) {
          s_.rodas_kink = true;
          if (s_.input.jumps_at(s_.t)) s_.needs_init = true;
        }
        continue;
      }
      const double t0 = s_.t;
      Vec y0;
      for (int k = 0; k < NS; ++k) y0(k) = s_.y[static_cast<std::size_t>(k)];
      jacobian(t0, y0, tout);
      double h = s_.h_next > 0 ? s_.h_next : std::numeric_limits<double>::infinity();
      if (s_.rodas_kink) h = std::min(h, s_.options.rodas_kink_factor / std::max(jQQ_, 1e-300));
      const double hmax = s_.pinned() ? s_.options.max_step_pinned_s : s_.options.max_step_s;
      if (hmax > 0) h = std::min(h, hmax);
      // Land on tout exactly; stretch a step by up to 10 % rather than leave a sliver.
      bool lands = false;
      if (t0 + 1.1 * h >= tout) {
        h = tout - t0;
        lands = true;
      }
      Vec y1, err;
      double e = 0;
      for (;;) {
        const double hmin = 1e-15 * std::max(1.0, std::abs(t0));
        if (!(h > hmin))
          throw SimulatorError("Rodas4: step size " + std::to_string(h) +
                               " s below the minimum at t = " + std::to_string(t0) + " s");
        const bool ok = step(t0, y0, h, y1, err);
        e = ok ? error_norm(y0, y1, err) : std::numeric_limits<double>::infinity();
        if (e <= 1.0) break;
        ++s_.rejected;
        const double f = std::isfinite(e)
                             ? std::clamp(std::sqrt(std::sqrt(e)) / kSafety, 1.0, 1.0 / kMinFactor)
                             : 10.0;
        h /= f;
        lands = false;
      }
      ++s_.steps;
      s_.rodas_kink = false;
      const double fac = std::clamp(std::sqrt(std::sqrt(std::max(e, 1e-12))) / kSafety,
                                    1.0 / kMaxFactor, 1.0 / kMinFactor);
      s_.h_next = h / fac;
      // Contacts: a stop reached or a release, within (t0, t0 + h].
      int found[2] = {0, 0};
      if (event(y0, y1, found)) {
        const double tau = locate(t0, y0, h, found, y1);
        s_.t = t0 + tau;
        for (int k = 0; k < NS; ++k) s_.y[static_cast<std::size_t>(k)] = y1(k);
        s_.process_root(found);
        if (++guard > 100000) throw SimulatorError("contact chattering: too many switches");
        continue;
      }
      s_.t = lands ? tout : t0 + h;
      for (int k = 0; k < NS; ++k) s_.y[static_cast<std::size_t>(k)] = y1(k);
      if (lands && s_.t == knot) {
        s_.rodas_kink = true;  // the input's slope changes here
        if (s_.input.jumps_at(s_.t)) s_.needs_init = true;
      }
    }
  }

 private:
  /// The input inside the present piece [t0, piece_end_): at and past its end the left limit,
  /// so that the stages at t0 + h of a step landing on a jump see the voltage before it
  /// (operator() returns the right-hand value at a jump's knot).
  double voltage(double t) const {
    return s_.voltage_at(
        t < piece_end_ ? t : std::nextafter(piece_end_, -std::numeric_limits<double>::infinity()));
  }

  template <typename T>
  void rhs(const T* x, const T& V, const model::EffectParamsT<T>& e, T* dx) {
    const auto terms = s_.table.eval(x[0]);
    const T m(s_.model.mass()), r(s_.params.r_ohm), g(s_.params.g_m_per_s2);
    if (s_.with_effects)
      effects_rhs<T>(terms, m, r, g, e, s_.C0, s_.pinned(), x, V, dx);
    else
      nominal_rhs<T>(terms, m, r, g, s_.pinned(), x, V, dx);
  }

  bool f(double t, const Vec& y, Vec& dy) {
    rhs<double>(y.data(), voltage(t), s_.effects, dy.data());
    return dy.allFinite();
  }

  /// J (all rows, dynamic columns), f(t0, y0) and df/dt at the step start; jQQ_ = |dQdot/dQ|.
  void jacobian(double t0, const Vec& y0, double tout) {
    std::array<JetR, NS> xj, dj;
    for (int k = 0; k < NS; ++k) xj[static_cast<std::size_t>(k)] = JetR(y0(k));
    for (int j = 0; j < ND; ++j)
      xj[static_cast<std::size_t>(dyn_[static_cast<std::size_t>(j)])].v[j] = 1.0;
    const JetR V(voltage(t0), ND);
    rhs<JetR>(xj.data(), V, ej_, dj.data());
    // V'(t0) inside the piece that starts at t0 (exact on linear pieces).
    const double dt = std::min(1e-9, 0.5 * (tout - t0));
    const double dVdt = s_.held ? 0.0 : (voltage(t0 + dt) - voltage(t0)) / dt;
    for (int r = 0; r < NS; ++r) {
      const JetR& d = dj[static_cast<std::size_t>(r)];
      f0_(r) = d.a;
      for (int j = 0; j < ND; ++j) J_(r, j) = d.v[j];
      ft_(r) = d.v[ND] * dVdt;
    }
    jQQ_ = std::abs(J_(2, 2));
  }

  /// x = W^{-1} b with W = fac I - J (J's quadrature columns zero).
  void solve(const Factor& lu, double fac, const Vec& b, Vec& x) const {
    Eigen::Matrix<double, ND, 1> bd;
    for (int j = 0; j < ND; ++j) bd(j) = b(dyn_[static_cast<std::size_t>(j)]);
    const Eigen::Matrix<double, ND, 1> xd = lu.solve(bd);
    for (int j = 0; j < ND; ++j) x(dyn_[static_cast<std::size_t>(j)]) = xd(j);
    for (int i = 0; i < NS - ND; ++i) {
      const int r = quad_[static_cast<std::size_t>(i)];
      x(r) = (b(r) + J_.row(r).dot(xd)) / fac;
    }
  }

  /// One Rodas4 step of length h from (t0, y0) with the Jacobian of jacobian(t0, y0).
  bool step(double t0, const Vec& y0, double h, Vec& y1, Vec& err) {
    const double fac = 1.0 / (h * kGamma);
    Eigen::Matrix<double, ND, ND> w;
    for (int i = 0; i < ND; ++i)
      for (int j = 0; j < ND; ++j)
        w(i, j) = (i == j ? fac : 0.0) - J_(dyn_[static_cast<std::size_t>(i)], j);
    const Factor lu(w);
    if (!lu.ok()) return false;
    Vec k1, k2, k3, k4, k5, fy, y, b;
    solve(lu, fac, f0_ + h * kD1 * ft_, k1);
    y = y0 + kA21 * k1;
    if (!f(t0 + kC2 * h, y, fy)) return false;
    solve(lu, fac, fy + h * kD2 * ft_ + (kC21 / h) * k1, k2);
    y = y0 + kA31 * k1 + kA32 * k2;
    if (!f(t0 + kC3 * h, y, fy)) return false;
    solve(lu, fac, fy + h * kD3 * ft_ + (kC31 * k1 + kC32 * k2) / h, k3);
    y = y0 + kA41 * k1 + kA42 * k2 + kA43 * k3;
    if (!f(t0 + kC4 * h, y, fy)) return false;
    solve(lu, fac, fy + h * kD4 * ft_ + (kC41 * k1 + kC42 * k2 + kC43 * k3) / h, k4);
    y = y0 + kA51 * k1 + kA52 * k2 + kA53 * k3 + kA54 * k4;
    if (!f(t0 + h, y, fy)) return false;
    solve(lu, fac, fy + (kC51 * k1 + kC52 * k2 + kC53 * k3 + kC54 * k4) / h, k5);
    y += k5;  // the embedded (order 3) solution
    if (!f(t0 + h, y, fy)) return false;
    solve(lu, fac, fy + (kC61 * k1 + kC62 * k2 + kC63 * k3 + kC64 * k4 + kC65 * k5) / h, err);
    y1 = y + err;
    return y1.allFinite();
  }

  /// Weighted RMS of the error estimate: the dynamic states with CVODE's tolerances and
  /// rodas_rtol; the energy integrals against the step's energy throughput (the increment of
  /// int |V i| dt) with rodas_energy_rtol, so that the errors of all steps add up to a fraction of
  /// int |V i| dt, the scale of the energy balance (15). Without the energy test a voltage jump's
  /// transient (i = dV/r for r C) was stepped over and (15) closed only to ~1e-4; weighed
  /// against the accumulated value (as CVODE does) the test controls nothing over a long run.
  /// int |V i| itself and the delivered charge (a copy of the current's integral) are not tested.
  /// One more component: the estimate's error of the step's energy balance
  /// (rodas_balance_rtol).
  double error_norm(const Vec& y0, const Vec& y1, const Vec& err) const {
    const double throughput = std::abs(y1(6) - y0(6));
    double sum = 0;
    int count = 0;
    for (int k = 0; k < NS; ++k) {
      const bool energy = (k >= 3 && k <= 5) || k == kEEff || k == kEThr;
      const bool dynamic = std::find(dyn_.begin(), dyn_.end(), k) != dyn_.end();
      if (!energy && !dynamic) continue;
      const double sk =
          s_.atol[static_cast<std::size_t>(k)] +
          (energy ? s_.options.rodas_energy_rtol * throughput
                  : s_.options.rodas_rtol * std::max(std::abs(y0(k)), std::abs(y1(k))));
      const double r = err(k) / sk;
      sum += r * r;
      ++count;
    }
    {  // the balance (15) of the nominal port; the effects' storage is left to the tests above
      const auto terms = s_.table.eval(y1(0));
      const model::StateT<double> x{y1(0), y1(1), y1(2)};
      const auto g = co_energy<double>(terms, x, s_.model.mass(), s_.params.g_m_per_s2);
      const double bal = g.q * err(0) + g.p * err(1) + g.Q * err(2) - (err(3) - err(4) - err(5));
      const double r = bal / (s_.atol[3] + s_.options.rodas_balance_rtol * throughput);
      sum += r * r;
      ++count;
    }
    return std::sqrt(sum / count);
  }

  /// The contact functions of the present mode (CVODE's f_root), with their directions.
  void contact_functions(const Vec& y, double g[2]) const {
    g[0] = g[1] = 0.0;  // every path writes both (GCC 12 cannot see it through the switch)
    switch (s_.mode) {
      case Contact::kNone:
        g[0] = y(0);
        g[1] = y(0) - s_.q_max;
        break;
      case Contact::kRest:
      case Contact::kFullZip:
        g[0] = s_.net_force(y.data());
        g[1] = 0.0;
        break;
    }
  }
  bool crossed(int which, double g0, double g1) const {
    switch (s_.mode) {
      case Contact::kNone:
        return which == 0 ? (g0 > 0 && g1 <= 0) : (g0 < 0 && g1 >= 0);
      case Contact::kRest:
        return which == 0 && g0 <= 0 && g1 > 0;
      case Contact::kFullZip:
        return which == 0 && g0 >= 0 && g1 < 0;
    }
    return false;
  }
  bool event(const Vec& y0, const Vec& y1, int found[2]) const {
    double g0[2], g1[2];
    contact_functions(y0, g0);
    contact_functions(y1, g1);
    for (int w = 0; w < 2; ++w) found[w] = crossed(w, g0[w], g1[w]) ? 1 : 0;
    return found[0] || found[1];
  }

  /// Step length tau in (0, h] at which the contact function `found` changes sign (the state
  /// just past it in y_out, as CVODE returns a root), by Illinois regula falsi.
  double locate(double t0, const Vec& y0, double h, const int found[2], Vec& y_out) {
    const int w = found[0] ? 0 : 1;
    double g0[2], g1[2];
    contact_functions(y0, g0);
    contact_functions(y_out, g1);
    double lo = 0, glo = g0[w], hi = h, ghi = g1[w];
    const double tol = 100 * 2.2e-16 * std::max(std::abs(t0), h);
    int side = 0;
    Vec y, err;
    for (int it = 0; it < 100 && hi - lo > tol; ++it) {
      double tau = hi - ghi * (hi - lo) / (ghi - glo);
      if (!(tau > lo && tau < hi)) tau = 0.5 * (lo + hi);
      tau = std::clamp(tau, lo + 0.1 * tol, hi - 0.1 * tol);
      if (!step(t0, y0, tau, y, err))
        throw SimulatorError("Rodas4: non-finite state locating a contact");
      double g[2];
      contact_functions(y, g);
      if (crossed(w, glo, g[w])) {
        hi = tau;
        ghi = g[w];
        y_out = y;
        if (side == +1) glo *= 0.5;
        side = +1;
      } else {
        lo = tau;
        glo = g[w];
        if (side == -1) ghi *= 0.5;
        side = -1;
      }
    }
    return hi;
  }

  Impl& s_;
  std::array<int, ND> dyn_;
  std::array<int, NS - ND> quad_{};
  model::EffectParamsT<JetR> ej_;
  Eigen::Matrix<double, NS, ND> J_;
  Vec f0_, ft_;
  double jQQ_ = 0;
  double piece_end_ = std::numeric_limits<double>::infinity();
};

}  // namespace

void Simulator::Impl::advance_rosenbrock(double t_end) {
  if (with_effects) {
    Rodas4<kNE, 6, Impl> r(*this, {0, 1, 2, kY, kXc, kW});
    r.advance(t_end);
  } else {
    Rodas4<kN, 3, Impl> r(*this, {0, 1, 2});
    r.advance(t_end);
  }
}

}  // namespace hasel::sim
