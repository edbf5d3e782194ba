#include "hasel/sim/simulator.hpp"

#include <ceres/jet.h>
#include <Eigen/Dense>
#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <limits>

namespace hasel::sim {

const char* to_string(Contact c) {
  switch (c) {
    case Contact::kNone: return "none";
    case Contact::kRest: return "rest";
    case Contact::kFullZip: return "full_zip";
  }
  return "?";
}

namespace {

constexpr int kN = 7;  // q, p, Q, E_in, E_damp, E_res, int |V i|
using Jet = ceres::Jet<double, kN>;
// With effects: + y (retention), x_c (creep), w (hysteresis), E_effects, E_threshold, int i dt.
constexpr int kNE = 13;
constexpr int kY = 7, kXc = 8, kW = 9, kEEff = 10, kEThr = 11, kQDel = 12;
using JetE = ceres::Jet<double, kNE>;

// RAII owners of SUNDIALS objects.
struct ContextDeleter { void operator()(SUNContext c) const { SUNContext_Free(&c); } };
struct VectorDeleter { void operator()(N_Vector v) const { N_VDestroy(v); } };
struct MatrixDeleter { void operator()(SUNMatrix m) const { SUNMatDestroy(m); } };
struct SolverDeleter { void operator()(SUNLinearSolver s) const { SUNLinSolFree(s); } };
struct CvodeDeleter { void operator()(void* mem) const { CVodeFree(&mem); } };

using ContextPtr = std::unique_ptr<std::remove_pointer_t<SUNContext>, ContextDeleter>;
using VectorPtr = std::unique_ptr<std::remove_pointer_t<N_Vector>, VectorDeleter>;
using MatrixPtr = std::unique_ptr<std::remove_pointer_t<SUNMatrix>, MatrixDeleter>;
using SolverPtr = std::unique_ptr<std::remove_pointer_t<SUNLinearSolver>, SolverDeleter>;
using CvodePtr = std::unique_ptr<void, CvodeDeleter>;

// Linear solver for CVODE's Newton matrix M = I - gamma J that uses the block structure of J:
// the energy integrals (and, with effects, the delivered charge) are quadratures, which no
// right-hand side reads, so their columns of J are zero and
//   M = [M_dd 0; M_qd I]   (d: the dynamic states, q: the quadratures).
// Solving M x = b is then an LU of M_dd (3 x 3, 6 x 6 with effects; Eigen's fixed-size
// PartialPivLU) and x_q = b_q - M_qd x_d
// instead of SUNDIALS' dense LU of the whole 7 x 7 (13 x 13) matrix. Every new Jacobian is
// checked for the structure (check_structure), and one without it goes to SUNDIALS' dense
// solver, so the answer is the same up to rounding either way. Closed-loop Fig. 8 (11.5 s,
// rtol 1e-6; CVODE's counters equal to a few steps in 850000): 24 % fewer instructions
// (16.9e9 -> 12.8e9 with f_linsys, which fills only the blocks used), CPU 1.61 -> 1.34 s.
struct BlockSolver {
  static constexpr int kMaxD = 6;
  SUNLinearSolver dense = nullptr;  // fallback (owned by the Impl)
  int n = 0, nd = 0;
  std::array<int, kNE> dyn{}, quad{};  // dynamic / quadrature state indices
  bool use_dense = false;
  Eigen::PartialPivLU<Eigen::Matrix<double, 3, 3>> lu3;  // M_dd of the nominal model
  Eigen::PartialPivLU<Eigen::Matrix<double, 6, 6>> lu6;  // M_dd with effects
  Eigen::Matrix<double, kNE, kMaxD> mqd;                 // M_qd (rows: quadratures)

  static BlockSolver* self(SUNLinearSolver S) { return static_cast<BlockSolver*>(S->content); }

  /// Whether J's quadrature columns are zero (decided at each Jacobian evaluation).
  void check_structure(SUNMatrix J) {
    use_dense = false;
    for (int jq = 0; jq < n - nd && !use_dense; ++jq)
      for (int r = 0; r < n; ++r)
        if (SM_ELEMENT_D(J, r, quad[jq]) != 0.0) {
          use_dense = true;
          break;
        }
  }

  /// A = I - gamma J: with the structure only the blocks M_dd and M_qd that setup reads.
  void fill(SUNMatrix J, SUNMatrix A, double gamma) const {
    if (use_dense) {
      for (int c = 0; c < n; ++c)
        for (int r = 0; r < n; ++r)
          SM_ELEMENT_D(A, r, c) = (r == c ? 1.0 : 0.0) - gamma * SM_ELEMENT_D(J, r, c);
      return;
    }
    for (int jd = 0; jd < nd; ++jd) {
      const int c = dyn[jd];
      for (int r = 0; r < n; ++r) SM_ELEMENT_D(A, r, c) = -gamma * SM_ELEMENT_D(J, r, c);
      SM_ELEMENT_D(A, c, c) += 1.0;
    }
  }

  static int setup(SUNLinearSolver S, SUNMatrix A) {
    BlockSolver& b = *self(S);
    if (b.use_dense) return SUNLinSolSetup(b.dense, A);
    return b.nd == 3 ? b.setup_fixed<3>(A, b.lu3) : b.setup_fixed<6>(A, b.lu6);
  }

  // Eigen's fixed-size LU with partial pivoting (as SUNDlsMat_denseGETRF, unrolled).
  template <int ND, typename LU>
  int setup_fixed(SUNMatrix A, LU& lu) {
    Eigen::Matrix<double, ND, ND> mdd;
    for (int i = 0; i < ND; ++i)
      for (int j = 0; j < ND; ++j) mdd(i, j) = SM_ELEMENT_D(A, dyn[i], dyn[j]);
    for (int i = 0; i < n - ND; ++i)
      for (int j = 0; j < ND; ++j) mqd(i, j) = SM_ELEMENT_D(A, quad[i], dyn[j]);
    lu.compute(mdd);
    // A zero pivot: singular (CVODE treats the failure as recoverable and retries).
    if ((lu.matrixLU().diagonal().array() == 0.0).any()) return SUNLS_LUFACT_FAIL;
    return SUNLS_SUCCESS;
  }

  template <int ND, typename LU>
  void solve_fixed(const LU& lu, const double* rhs, double* out) const {
    Eigen::Matrix<double, ND, 1> bd;
    for (int i = 0; i < ND; ++i) bd(i) = rhs[dyn[i]];
    const Eigen::Matrix<double, ND, 1> z = lu.solve(bd);
    for (int i = 0; i < n - ND; ++i) out[quad[i]] = rhs[quad[i]] - mqd.row(i).head<ND>().dot(z);
    for (int i = 0; i < ND; ++i) out[dyn[i]] = z(i);
  }

  static int solve(SUNLinearSolver S, SUNMatrix A, N_Vector x, N_Vector bv, realtype tol) {
    BlockSolver& b = *self(S);
    if (b.use_dense) return SUNLinSolSolve(b.dense, A, x, bv, tol);
    const double* rhs = N_VGetArrayPointer(bv);
    double* out = N_VGetArrayPointer(x);
    if (b.nd == 3) b.solve_fixed<3>(b.lu3, rhs, out);
    else b.solve_fixed<6>(b.lu6, rhs, out);
    return SUNLS_SUCCESS;
  }

  /// A SUNLinearSolver whose content is `this` (which must outlive it).
  SUNLinearSolver make(SUNContext ctx) {
    SUNLinearSolver S = SUNLinSolNewEmpty(ctx);
    if (!S) return nullptr;
    S->content = this;
    S->ops->gettype = [](SUNLinearSolver) { return SUNLINEARSOLVER_DIRECT; };
    S->ops->getid = [](SUNLinearSolver) { return SUNLINEARSOLVER_CUSTOM; };
    S->ops->initialize = [](SUNLinearSolver S) { return SUNLinSolInitialize(self(S)->dense); };
    S->ops->setup = &BlockSolver::setup;
    S->ops->solve = &BlockSolver::solve;
    S->ops->lastflag = [](SUNLinearSolver S) { return SUNLinSolLastFlag(self(S)->dense); };
    S->ops->free = [](SUNLinearSolver S) {
      S->content = nullptr;
      SUNLinSolFreeEmpty(S);
      return SUNLS_SUCCESS;
    };
    return S;
  }
};

}  // namespace

struct Simulator::Impl {
  model::ModelParams params;
  model::EffectParams effects;
  bool with_effects;
  int n;  // state size: kN, or kNE with effects
  double C0;  // C(q = 0): normalisation of the retention state
  model::HaselModel model;
  model::HaselModelT<Jet> jet_model;
  model::HaselModelT<JetE> jet_model_e;
  model::EffectParamsT<JetE> jet_effects;
  SimOptions options;
  double q_max;
  PiecewiseLinear input;
  bool held = true;
  double held_v = 0.0;
  Contact mode = Contact::kNone;
  double t = 0.0;
  std::array<double, kNE> y{};
  std::vector<std::pair<double, double>> q_history;  // (t, q) where advance_to returned (sensor_delay)
  EnergyAccount energy;
  std::vector<ContactEvent> events;
  std::string last_error;
  long steps = 0;
  // CVODE's counters of the runs before the last (Re)Init: CVodeReInit zeroes them.
  std::array<long, 7> banked{};  // nst, nfe, nls, netf, nni, nncf, nje
  bool needs_init = true;
  bool mode_decided = false;
  double last_tstop = std::numeric_limits<double>::quiet_NaN();
  double t_cvode = 0.0;  // CVODE's internal time: the end of its last step
  bool root_pending = false;  // CVODE found a root beyond the last output time
  double root_t = 0.0;
  std::array<double, kNE> root_y{};
  std::array<int, 2> root_found{};

  ContextPtr ctx;
  VectorPtr yv;
  VectorPtr abstol;
  MatrixPtr jac;
  MatrixPtr jsaved;  // the Jacobian of the last evaluation (f_linsys)
  SolverPtr dense_solver;
  BlockSolver block;
  SolverPtr solver;  // the BlockSolver, after dense_solver (freed first)
  CvodePtr cvode;

  Impl(model::ModelParams p, model::EffectParams e, double m, SimOptions o)
      : params(p),
        effects(e),
        with_effects(e.any()),
        n(e.any() ? kNE : kN),
        C0(model::HaselModel(p, 0.1).capacitance(0.0)),
        model(p, model_mass(e, m)),
        jet_model(p.cast<Jet>(), Jet(model_mass(e, m))),
        jet_model_e(p.cast<JetE>(), JetE(model_mass(e, m))),
        jet_effects(e.map<JetE>([](double x) { return JetE(x); })),
        options(o),
        q_max(model.full_zip_stroke()) {
    SUNContext c = nullptr;
    if (SUNContext_Create(nullptr, &c) != 0) throw SimulatorError("SUNContext_Create failed");
    ctx.reset(c);
    yv.reset(N_VNew_Serial(n, ctx.get()));
    abstol.reset(N_VNew_Serial(n, ctx.get()));
    jac.reset(SUNDenseMatrix(n, n, ctx.get()));
    jsaved.reset(SUNDenseMatrix(n, n, ctx.get()));
    if (!yv || !abstol || !jac || !jsaved) throw SimulatorError("SUNDIALS allocation failed");
    // Fused vector operations: N_VLinearCombination & co. in one loop instead of a chain of
    // N_VLinearSum calls (CVODE's vector calls dominate for a system this small).
    N_VEnableFusedOps_Serial(yv.get(), SUNTRUE);
    dense_solver.reset(SUNLinSol_Dense(yv.get(), jac.get(), ctx.get()));
    if (!dense_solver) throw SimulatorError("SUNLinSol_Dense failed");
    block.dense = dense_solver.get();
    block.n = n;
    if (with_effects) {
      block.nd = 6;
      block.dyn = {0, 1, 2, kY, kXc, kW};
      block.quad = {3, 4, 5, 6, kEEff, kEThr, kQDel};
    } else {
      block.nd = 3;
      block.dyn = {0, 1, 2};
      block.quad = {3, 4, 5, 6};
    }
    solver.reset(block.make(ctx.get()));
    if (!solver) throw SimulatorError("SUNLinSolNewEmpty failed");
    double* a = N_VGetArrayPointer(abstol.get());
    a[0] = o.atol_q_m;
    a[1] = o.atol_p_kgmps;
    a[2] = o.atol_Q_C;
    a[3] = a[4] = a[5] = o.atol_energy_J;
    // int |V i| dt is only the scale of the energy-balance error: kept out of the error test
    // and the Newton convergence test (a huge tolerance gives it zero weight), since its
    // kink at every sign change of the current cost error-test failures (bench: 3131 -> 2603
    // steps). It is integrated on the steps the other states choose. 1e100, not 1e300: with
    // the weight 1e-300 every weighted norm squares a product near 1e-300 and underflows
    // into subnormals, which the FPU handles in microcode; that alone took 13 % of the
    // closed-loop Fig. 8 (1.87 -> 1.62 s CPU, the same steps to the last one, as with
    // flush-to-zero). (x 1e-100)^2 stays normal and is still nothing beside the other terms.
    a[6] = 1e100;
    if (with_effects) {
      a[kY] = o.atol_Q_C / C0;  // y is a voltage: the charge tolerance over C(0)
      a[kXc] = o.atol_q_m;
      a[kW] = 1e-9;
      a[kEEff] = a[kEThr] = o.atol_energy_J;
      a[kQDel] = o.atol_Q_C;
    }
  }

  static double model_mass(const model::EffectParams& e, double m) {
    return e.on(model::Effect::kLoadMassError) ? m * e[model::EffectParamId::kMassScale] : m;
  }

  double voltage_at(double tt) const { return held ? held_v : input(tt); }

  void check(int flag, const char* call) {
    if (flag < 0) {
      std::string msg = std::string(call) + " failed: " + CVodeGetReturnFlagName(flag);
      if (!last_error.empty()) msg += ": " + last_error;
      last_error.clear();
      throw SimulatorError(msg);
    }
  }

  // Right-hand side, templated so that the Jacobian comes from Jets.
  template <typename T>
  void rhs(const model::HaselModelT<T>& m, const T* x, const T& V, T* dx) const {
    const model::StateT<T> s{x[0], x[1], x[2]};
    const auto terms = m.stroke_terms(s.q);
    const auto e = m.gradient(s, terms);
    const T i = (V - e.Q) / m.params().r_ohm;
    T qdot = e.p;
    T pdot = -e.q - terms.b * e.p;
    if (mode != Contact::kNone) {  // pinned at a stop
      qdot = T(0);
      pdot = T(0);
    }
    dx[0] = qdot;
    dx[1] = pdot;
    dx[2] = i;
    dx[3] = V * i;
    dx[4] = terms.b * qdot * qdot;
    dx[5] = m.params().r_ohm * i * i;
    using std::abs;
    dx[6] = abs(V * i);
  }

  // Right-hand side of the model with effects (state layout kNE).
  template <typename T>
  void rhs_effects(const model::HaselModelT<T>& m, const model::EffectParamsT<T>& e, const T* x,
                   const T& V, T* dx) const {
    const auto terms = m.stroke_terms(x[0]);
    const T r_ohm = m.params().r_ohm;
    const T Vc = x[2] / terms.C;
    const T qdot = x[1] / m.mass();
    const auto r = model::effect_rates(e, C0, x[0], qdot, terms.C, terms.dC_dq, Vc, x[kY],
                                       x[kXc], x[kW]);
    const T i = model::amplifier_current(e, (V - Vc) / r_ohm);
    const T S = model::electrostatic_square(e, Vc * Vc);
    const T dH_dq = terms.dHs_dq - S * terms.dC_dq / T(2) + m.mass() * m.params().g_m_per_s2 + r.dH_dq;
    T qd = qdot;
    T pdot = -dH_dq - terms.b * qdot - r.friction;
    if (mode != Contact::kNone) {  // pinned at a stop
      qd = T(0);
      pdot = T(0);
    }
    dx[0] = qd;
    dx[1] = pdot;
    dx[2] = i - r.i_node;
    dx[3] = V * i;
    dx[4] = terms.b * qd * qd;
    dx[5] = (V - Vc) * i;
    using std::abs;
    dx[6] = abs(V * i);
    dx[kY] = r.y_dot;
    dx[kXc] = r.xc_dot;
    dx[kW] = r.w_dot;
    dx[kEEff] = r.dissipated;
    dx[kEThr] = (Vc * Vc - S) * terms.dC_dq / T(2) * qd;
    dx[kQDel] = i;
  }

  /// Net force -dH/dq (without damping and friction), the contact release criterion.
  double net_force(const double* x) const {
    if (with_effects) {
      const auto terms = model.stroke_terms(x[0]);
      const double Vc = x[2] / terms.C;
      const auto r = model::effect_rates(effects, C0, x[0], x[1] / model.mass(), terms.C,
                                         terms.dC_dq, Vc, x[kY], x[kXc], x[kW]);
      return -(terms.dHs_dq - model::electrostatic_square(effects, Vc * Vc) * terms.dC_dq / 2 +
               model.mass() * params.g_m_per_s2 + r.dH_dq);
    }
    const model::State s{x[0], x[1], x[2]};
    return -model.gradient(s).q;
  }

  /// Energy stored in the effect branches at state x.
  double effect_storage(const double* x) const {
    if (!with_effects) return 0.0;
    const auto terms = model.stroke_terms(x[0]);
    return model::effect_rates(effects, C0, x[0], x[1] / model.mass(), terms.C, terms.dC_dq,
                               x[2] / terms.C, x[kY], x[kXc], x[kW])
        .stored;
  }

  static int f_rhs(realtype tt, N_Vector yy, N_Vector yd, void* ud) {
    auto* self = static_cast<Impl*>(ud);
    const double* x = N_VGetArrayPointer(yy);
    double* d = N_VGetArrayPointer(yd);
    if (self->with_effects) {
      self->rhs_effects<double>(self->model, self->effects, x, self->voltage_at(tt), d);
      for (int k = 0; k < kNE; ++k)
        if (!std::isfinite(d[k])) return 1;
      return 0;
    }
    self->rhs<double>(self->model, x, self->voltage_at(tt), d);
    for (int k = 0; k < kN; ++k)
      if (!std::isfinite(d[k])) return 1;  // recoverable: CVODE retries a smaller step
    return 0;
  }

  static int f_jac(realtype tt, N_Vector yy, N_Vector, SUNMatrix J, void* ud, N_Vector,
                   N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(ud);
    const double* x = N_VGetArrayPointer(yy);
    if (self->with_effects) {
      std::array<JetE, kNE> xj, dj;
      for (int k = 0; k < kNE; ++k) xj[k] = JetE(x[k], k);
      self->rhs_effects<JetE>(self->jet_model_e, self->jet_effects, xj.data(),
                              JetE(self->voltage_at(tt)), dj.data());
      for (int r = 0; r < kNE; ++r)
        for (int c = 0; c < kNE; ++c) {
          const double v = dj[r].v[c];
          if (!std::isfinite(v)) return 1;
          SM_ELEMENT_D(J, r, c) = v;
        }
      return 0;
    }
    std::array<Jet, kN> xj, dj;
    for (int k = 0; k < kN; ++k) xj[k] = Jet(x[k], k);
    self->rhs<Jet>(self->jet_model, xj.data(), Jet(self->voltage_at(tt)), dj.data());
    for (int r = 0; r < kN; ++r)
      for (int c = 0; c < kN; ++c) {
        const double v = dj[r].v[c];
        if (!std::isfinite(v)) return 1;
        SM_ELEMENT_D(J, r, c) = v;
      }
    return 0;
  }

  // CVODE's linear system A = I - gamma J (CVodeSetLinSysFn): J from f_jac into jsaved when
  // CVODE asks for a new one (!jok), else the saved J; the BlockSolver fills and factors only
  // the blocks it uses (CVODE's own version copies and scales the whole matrix every setup).
  static int f_linsys(realtype tt, N_Vector yy, N_Vector fy, SUNMatrix A, booleantype jok,
                      booleantype* jcur, realtype gamma, void* ud, N_Vector t1, N_Vector t2,
                      N_Vector t3) {
    auto* self = static_cast<Impl*>(ud);
    SUNMatrix J = self->jsaved.get();
    *jcur = SUNFALSE;
    if (!jok) {
      const int r = f_jac(tt, yy, fy, J, ud, t1, t2, t3);
      if (r != 0) return r;
      self->block.check_structure(J);
      *jcur = SUNTRUE;
    }
    self->block.fill(J, A, gamma);
    return 0;
  }

  static int f_root(realtype, N_Vector yy, realtype* g, void* ud) {
    auto* self = static_cast<Impl*>(ud);
    const double* x = N_VGetArrayPointer(yy);
    switch (self->mode) {
      case Contact::kNone:
        g[0] = x[0];                  // reaches the rest stop from above
        g[1] = x[0] - self->q_max;    // reaches full zip from below
        break;
      case Contact::kRest:
        g[0] = self->net_force(x);    // turns upward: release
        g[1] = 1.0;
        break;
      case Contact::kFullZip:
        g[0] = self->net_force(x);    // turns downward: release
        g[1] = -1.0;
        break;
    }
    return 0;
  }

  static void f_err(int, const char* module, const char* function, char* msg, void* ud) {
    auto* self = static_cast<Impl*>(ud);
    self->last_error = std::string(module) + "/" + function + ": " + msg;
  }

  void init_cvode() {
    double* yd = N_VGetArrayPointer(yv.get());
    for (int k = 0; k < n; ++k) yd[k] = y[k];
    if (!cvode) {
      cvode.reset(CVodeCreate(CV_BDF, ctx.get()));
      if (!cvode) throw SimulatorError("CVodeCreate failed");
      void* mem = cvode.get();
      check(CVodeSetErrHandlerFn(mem, &Impl::f_err, this), "CVodeSetErrHandlerFn");
      check(CVodeInit(mem, &Impl::f_rhs, t, yv.get()), "CVodeInit");
      check(CVodeSetUserData(mem, this), "CVodeSetUserData");
      check(CVodeSVtolerances(mem, options.rtol, abstol.get()), "CVodeSVtolerances");
      check(CVodeSetLinearSolver(mem, solver.get(), jac.get()), "CVodeSetLinearSolver");
      check(CVodeSetLinSysFn(mem, &Impl::f_linsys), "CVodeSetLinSysFn");
      check(CVodeSetMaxNumSteps(mem, options.max_steps_per_call), "CVodeSetMaxNumSteps");
      check(CVodeRootInit(mem, 2, &Impl::f_root), "CVodeRootInit");
      check(CVodeSetNonlinConvCoef(mem, options.nonlin_conv_coef), "CVodeSetNonlinConvCoef");
      check(CVodeSetMaxOrd(mem, options.max_order), "CVodeSetMaxOrd");
    } else {
      const auto c = counters();
      for (std::size_t k = 0; k < banked.size(); ++k) banked[k] += c[k];
      check(CVodeReInit(cvode.get(), t, yv.get()), "CVodeReInit");
    }
    set_root_direction();
    const double hmax = mode == Contact::kNone ? options.max_step_s : options.max_step_pinned_s;
    check(CVodeSetMaxStep(cvode.get(), hmax > 0 ? hmax : 0.0), "CVodeSetMaxStep");
    last_tstop = std::numeric_limits<double>::quiet_NaN();
    needs_init = false;
  }

  void set_root_direction() {
    int dir[2] = {0, 0};
    switch (mode) {
      case Contact::kNone: dir[0] = -1; dir[1] = +1; break;
      case Contact::kRest: dir[0] = +1; break;
      case Contact::kFullZip: dir[0] = -1; break;
    }
    check(CVodeSetRootDirection(cvode.get(), dir), "CVodeSetRootDirection");
  }

  // Decide the contact mode from the state (at start, after jumps and at roots).
  void settle_contact() {
    const double q = y[0];
    const double F = net_force(y.data());
    if (mode == Contact::kNone) {
      if (q <= 0.0 && y[1] <= 0.0) {
        pin(Contact::kRest, 0.0);
        if (F > 0.0) release();
      } else if (q >= q_max && y[1] >= 0.0) {
        pin(Contact::kFullZip, q_max);
        if (F < 0.0) release();
      }
    } else if (mode == Contact::kRest && F > 0.0) {
      release();
    } else if (mode == Contact::kFullZip && F < 0.0) {
      release();
    }
  }

  void pin(Contact c, double q_stop) {
    const double loss = y[1] * y[1] / (2.0 * model.mass());
    energy.impact_J += loss;
    y[0] = q_stop;
    y[1] = 0.0;
    mode = c;
    events.push_back({t, c, true, loss});
  }

  void release() {
    events.push_back({t, mode, false, 0.0});
    mode = Contact::kNone;
  }

  void sync_energy() {
    energy.input_J = y[3];
    energy.damping_J = y[4];
    energy.resistive_J = y[5];
    energy.abs_input_J = y[6];
    if (with_effects) {
      energy.effect_dissipation_J = y[kEEff];
      energy.threshold_work_J = y[kEThr];
    }
  }

  void record_history() {
    if (!effects.on(model::Effect::kSensorDelay)) return;
    if (!q_history.empty() && q_history.back().first >= t) q_history.back() = {t, y[0]};
    else q_history.emplace_back(t, y[0]);
    // Keep what q(t - tau) can still need (one entry before t - tau).
    const double keep = t - effects[model::EffectParamId::kDelay];
    std::size_t drop = 0;
    while (drop + 1 < q_history.size() && q_history[drop + 1].first <= keep) ++drop;
    if (drop > 256) q_history.erase(q_history.begin(), q_history.begin() + static_cast<long>(drop));
  }

  /// q(t - tau_d), linear interpolation in the history (sensor_delay); q otherwise.
  double measured_stroke() const {
    if (!effects.on(model::Effect::kSensorDelay) || q_history.empty()) return y[0];
    const double tq = t - effects[model::EffectParamId::kDelay];
    if (tq <= q_history.front().first) return q_history.front().second;
    if (tq >= q_history.back().first) return q_history.back().second;
    const auto it = std::lower_bound(q_history.begin(), q_history.end(), tq,
                                     [](const auto& a, double v) { return a.first < v; });
    const auto& b = *it;
    const auto& a = *(it - 1);
    const double f = (tq - a.first) / (b.first - a.first);
    return (1 - f) * a.second + f * b.second;
  }

  // Handle a root CVODE returned at (t, y): pin on the stop reached or release from it.
  void process_root(const int found[2]) {
    if (mode == Contact::kNone) {
      if (found[0]) pin(Contact::kRest, 0.0);
      else if (found[1]) pin(Contact::kFullZip, q_max);
      const double F = net_force(y.data());
      if ((mode == Contact::kRest && F > 0.0) || (mode == Contact::kFullZip && F < 0.0))
        release();
    } else {
      release();
    }
    needs_init = true;
    mode_decided = true;
  }

  std::array<long, 7> counters() const {
    std::array<long, 7> c{};
    if (!cvode) return c;
    CVodeGetNumSteps(cvode.get(), &c[0]);
    CVodeGetNumRhsEvals(cvode.get(), &c[1]);
    CVodeGetNumLinSolvSetups(cvode.get(), &c[2]);
    CVodeGetNumErrTestFails(cvode.get(), &c[3]);
    CVodeGetNumNonlinSolvIters(cvode.get(), &c[4]);
    CVodeGetNumNonlinSolvConvFails(cvode.get(), &c[5]);
    CVodeGetNumJacEvals(cvode.get(), &c[6]);
    return c;
  }

  // HASEL_CVODE_STATS: this run's counters (since the last (Re)Init), then the totals.
  void print_stats() const {
    const auto c = counters();
    std::fprintf(stderr,
                 "t=%g nst=%ld nfe=%ld nls=%ld netf=%ld nni=%ld nncf=%ld nje=%ld | total nst=%ld "
                 "nfe=%ld nls=%ld netf=%ld nni=%ld nncf=%ld nje=%ld\n",
                 t, c[0], c[1], c[2], c[3], c[4], c[5], c[6], banked[0] + c[0], banked[1] + c[1],
                 banked[2] + c[2], banked[3] + c[3], banked[4] + c[4], banked[5] + c[5],
                 banked[6] + c[6]);
  }

  // CVODE is driven one internal step at a time (CV_ONE_STEP) and the outputs are CVODE's own
  // interpolant (CVodeGetDky), which is what CV_NORMAL returns too. Done here, it saves the
  // second interpolation CV_NORMAL makes at every output for its root check and the entry
  // cost of a CVode call per output. A root found beyond the output time stays pending: the
  // outputs before it are interpolated from the same step, and the switch happens when time
  // reaches it (unless a new input or load restarts CVODE first, which forgets it).
  void advance_to(double t_end) {
    if (!(t_end >= t)) throw SimulatorError("advance_to: time must not go back");
    int guard = 0;
    long steps_this_call = 0;
    while (t < t_end) {
      if (needs_init) {
        // After a root the mode was just decided from the exact switching state; deciding it
        // again from a force that is zero to rounding would undo the switch.
        if (!mode_decided) settle_contact();
        mode_decided = false;
        init_cvode();
        t_cvode = t;
        root_pending = false;
      }
      // CVODE may step past t_end and interpolate back (that is what keeps steps long); it
      // must not step past a knot of the input, where the right-hand side kinks or jumps.
      const double knot = held ? std::numeric_limits<double>::infinity() : input.next_knot_after(t);
      const double tout = std::min(t_end, knot);
      if (root_pending && root_t <= tout) {
        t = root_t;
        y = root_y;
        root_pending = false;
        process_root(root_found.data());
        if (++guard > 100000) throw SimulatorError("contact chattering: too many switches");
        continue;
      }
      if (t_cvode >= tout) {  // inside the last step: interpolate
        check(CVodeGetDky(cvode.get(), tout, 0, yv.get()), "CVodeGetDky");
        const double* yd = N_VGetArrayPointer(yv.get());
        for (int k = 0; k < n; ++k) y[k] = yd[k];
        t = tout;
        if (!held && t == knot && input.jumps_at(t))
          needs_init = true;  // restart after a jump of the input (a kink needs only the stop)
        continue;
      }
      if (root_pending) {
        // Cannot happen: a pending root lies inside the last step, so tout < root_t <= t_cvode.
        throw SimulatorError("internal: stepping past a pending root");
      }
      if (knot != last_tstop) {
        check(CVodeSetStopTime(cvode.get(), std::isfinite(knot) ? knot : 1e300), "CVodeSetStopTime");
        last_tstop = knot;
      }
      if (++steps_this_call > options.max_steps_per_call) {
        throw SimulatorError("CVode failed: CV_TOO_MUCH_WORK: more than " +
                             std::to_string(options.max_steps_per_call) + " steps before t = " +
                             std::to_string(t_end) + " s (SimOptions::max_steps_per_call)");
      }
      double tret = t;
      const int flag = CVode(cvode.get(), tout, yv.get(), &tret, CV_ONE_STEP);
      check(flag, "CVode");
      check(CVodeGetCurrentTime(cvode.get(), &t_cvode), "CVodeGetCurrentTime");
      if (flag == CV_ROOT_RETURN) {
        check(CVodeGetRootInfo(cvode.get(), root_found.data()), "CVodeGetRootInfo");
        const double* yd = N_VGetArrayPointer(yv.get());
        for (int k = 0; k < n; ++k) root_y[k] = yd[k];
        root_t = tret;
        root_pending = true;
      }
    }
    if (cvode) {
      long nst = 0;
      CVodeGetNumSteps(cvode.get(), &nst);
      steps = banked[0] + nst;
      static const bool stats_wanted = std::getenv("HASEL_CVODE_STATS") != nullptr;
      if (stats_wanted) print_stats();
    }
    sync_energy();
    record_history();
  }
};

Simulator::Simulator(model::ModelParams params, double load_mass_kg, SimOptions options)
    : Simulator(params, model::EffectParams{}, load_mass_kg, options) {}

Simulator::Simulator(model::ModelParams params, model::EffectParams effects, double load_mass_kg,
                     SimOptions options) {
  if (!(load_mass_kg > 0) || !std::isfinite(load_mass_kg))
    throw SimulatorError("load mass must be positive and finite");
  impl_ = std::make_unique<Impl>(params, effects, load_mass_kg, options);
  reset();
}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

void Simulator::reset(const model::State& x0, double t0_s) {
  auto& m = *impl_;
  m.t = t0_s;
  m.y = {x0.q, x0.p, x0.Q, 0, 0, 0, 0};
  if (m.with_effects) {
    // Branches at rest with the electrodes: V2 = Q/C, x_c = q, w = 0 (virgin hysteresis).
    m.y[kY] = x0.Q / m.C0;
    m.y[kXc] = x0.q;
    m.y[kQDel] = x0.Q;
  }
  m.q_history.clear();
  m.record_history();
  m.energy = {};
  m.events.clear();
  m.mode = Contact::kNone;
  m.needs_init = true;
}

void Simulator::set_voltage(double v_V) {
  if (!std::isfinite(v_V)) throw SimulatorError("set_voltage: voltage is not finite");
  auto& m = *impl_;
  if (!m.held || m.held_v != v_V) m.needs_init = true;
  m.held = true;
  m.held_v = v_V;
}

void Simulator::set_input(PiecewiseLinear signal) {
  // Always a restart, even when the new signal continues the old one: keeping CVODE's history
  // across the control periods of the plant simulator (one piece per period, a kink at its
  // start) was tried and took more steps (about 137 per 1 ms period against 120 with the
  // restart, closed-loop Fig. 8): high-order steps fail their error test at every kink.
  // Tried again with nonlin_conv_coef 0.01 (and a knot at the period end, so that CVODE
  // stops there): 3 % fewer steps (824000 against 852000 over Fig. 8's 11.5 s) but 14 % more
  // error-test failures, 6 times the convergence failures and 2 % more instructions; a
  // CVodeSetInitStep after the restart (previous last step, or 1 % .. 30 % of r C) instead
  // of CVODE's own estimate did not help either (0 .. +1 % steps, up to 60 % more error-test
  // failures).
  impl_->input = std::move(signal);
  impl_->held = false;
  impl_->needs_init = true;
}

void Simulator::set_load_mass(double m_kg) {
  if (!(m_kg > 0) || !std::isfinite(m_kg))
    throw SimulatorError("set_load_mass: mass must be positive and finite");
  auto& m = *impl_;
  const model::State x{m.y[0], m.y[1], m.y[2]};
  const double h_before = m.model.hamiltonian(x) + m.effect_storage(m.y.data());
  const double mm = Impl::model_mass(m.effects, m_kg);
  m.model.set_mass(mm);
  m.jet_model.set_mass(Jet(mm));
  m.jet_model_e.set_mass(JetE(mm));
  m.energy.load_change_J += m.model.hamiltonian(x) + m.effect_storage(m.y.data()) - h_before;
  m.needs_init = true;
}

void Simulator::advance_to(double t_s) { impl_->advance_to(t_s); }
double Simulator::time() const { return impl_->t; }
model::State Simulator::state() const { return {impl_->y[0], impl_->y[1], impl_->y[2]}; }
double Simulator::voltage() const { return impl_->voltage_at(impl_->t); }
double Simulator::load_mass() const { return impl_->model.mass(); }
Contact Simulator::contact() const { return impl_->mode; }
const EnergyAccount& Simulator::energy() const { return impl_->energy; }
const std::vector<ContactEvent>& Simulator::contact_events() const { return impl_->events; }
const model::HaselModel& Simulator::model() const { return impl_->model; }
long Simulator::steps_taken() const { return impl_->steps; }
double Simulator::delivered_charge() const {
  return impl_->with_effects ? impl_->y[kQDel] : impl_->y[2];
}
const model::EffectParams& Simulator::effects() const { return impl_->effects; }

SimPoint Simulator::sample() const {
  const auto x = state();
  const double V = voltage();
  const auto& mdl = impl_->model;
  const auto terms = mdl.stroke_terms(x.q);
  const double u = (V - x.Q / terms.C) / mdl.params().r_ohm;
  if (!impl_->with_effects)
    return {impl_->t, V, x.q, x.p, x.Q, u, mdl.hamiltonian(x, terms), impl_->mode, x.q};
  const double i = model::amplifier_current(impl_->effects, u);
  const double H = mdl.hamiltonian(x, terms) + impl_->effect_storage(impl_->y.data());
  return {impl_->t, V, x.q, x.p, x.Q, i, H, impl_->mode, impl_->measured_stroke()};
}

std::vector<SimPoint> simulate(const model::ModelParams& params, double load_mass_kg,
                               const PiecewiseLinear& input, double duration_s,
                               double output_rate_Hz, const std::vector<LoadChange>& loads,
                               const SimOptions& options, EnergyAccount* energy_out) {
  return simulate(params, model::EffectParams{}, load_mass_kg, input, duration_s, output_rate_Hz,
                  loads, options, energy_out);
}

std::vector<SimPoint> simulate(const model::ModelParams& params, const model::EffectParams& effects,
                               double load_mass_kg, const PiecewiseLinear& input,
                               double duration_s, double output_rate_Hz,
                               const std::vector<LoadChange>& loads, const SimOptions& options,
                               EnergyAccount* energy_out) {
  if (!(output_rate_Hz > 0)) throw SimulatorError("output rate must be positive");
  Simulator sim(params, effects, load_mass_kg, options);
  sim.set_input(input);
  const auto n = static_cast<std::size_t>(std::floor(duration_s * output_rate_Hz + 1e-9));
  std::vector<SimPoint> out;
  out.reserve(n + 1);
  out.push_back(sim.sample());
  std::size_t next_load = 0;
  for (std::size_t k = 1; k <= n; ++k) {
    const double tk = static_cast<double>(k) / output_rate_Hz;
    while (next_load < loads.size() && loads[next_load].t_s <= tk) {
      sim.advance_to(std::max(sim.time(), loads[next_load].t_s));
      sim.set_load_mass(loads[next_load].mass_kg);
      ++next_load;
    }
    sim.advance_to(tk);
    out.push_back(sim.sample());
  }
  if (energy_out) *energy_out = sim.energy();
  return out;
}

}  // namespace hasel::sim
