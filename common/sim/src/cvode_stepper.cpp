// CVODE as the simulator's integrator (SimOptions::integrator = kCvode): its set-up, the
// right-hand side, Jacobian, linear system and root callbacks, and the stepping loop.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "simulator_impl.hpp"

namespace hasel::sim {

using namespace detail;

void Simulator::Impl::setup_cvode() {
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
  for (int k = 0; k < n; ++k) a[k] = atol[k];
}

void Simulator::Impl::check(int flag, const char* call) {
  if (flag < 0) {
    std::string msg = std::string(call) + " failed: " + CVodeGetReturnFlagName(flag);
    if (!last_error.empty()) msg += ": " + last_error;
    last_error.clear();
    throw SimulatorError(msg);
  }
}

int Simulator::Impl::f_rhs(realtype tt, N_Vector yy, N_Vector yd, void* ud) {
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

int Simulator::Impl::f_jac(realtype tt, N_Vector yy, N_Vector, SUNMatrix J, void* ud, N_Vector,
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
int Simulator::Impl::f_linsys(realtype tt, N_Vector yy, N_Vector fy, SUNMatrix A, booleantype jok,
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

int Simulator::Impl::f_root(realtype, N_Vector yy, realtype* g, void* ud) {
  auto* self = static_cast<Impl*>(ud);
  const double* x = N_VGetArrayPointer(yy);
  switch (self->mode) {
    case Contact::kNone:
      g[0] = x[0];                // reaches the rest stop from above
      g[1] = x[0] - self->q_max;  // reaches full zip from below
      break;
    case Contact::kRest:
      g[0] = self->net_force(x);  // turns upward: release
      g[1] = 1.0;
      break;
    case Contact::kFullZip:
      g[0] = self->net_force(x);  // turns downward: release
      g[1] = -1.0;
      break;
  }
  return 0;
}

void Simulator::Impl::f_err(int, const char* module, const char* function, char* msg, void* ud) {
  auto* self = static_cast<Impl*>(ud);
  self->last_error = std::string(module) + "/" + function + ": " + msg;
}

void Simulator::Impl::init_cvode() {
  double* yd = N_VGetArrayPointer(yv.get());
  for (int k = 0; k < n; ++k) yd[k] = y[k];
  if (!cvode) {
    cvode.reset(CVodeCreate(CV_BDF, ctx.get()));
    if (!cvode) throw SimulatorError("CVodeCreate failed");
    void* mem = cvode.get();
    check(CVodeSetErrHandlerFn(mem, &Simulator::Impl::f_err, this), "CVodeSetErrHandlerFn");
    check(CVodeInit(mem, &Simulator::Impl::f_rhs, t, yv.get()), "CVodeInit");
    check(CVodeSetUserData(mem, this), "CVodeSetUserData");
    check(CVodeSVtolerances(mem, options.rtol, abstol.get()), "CVodeSVtolerances");
    check(CVodeSetLinearSolver(mem, solver.get(), jac.get()), "CVodeSetLinearSolver");
    check(CVodeSetLinSysFn(mem, &Simulator::Impl::f_linsys), "CVodeSetLinSysFn");
    check(CVodeSetMaxNumSteps(mem, options.max_steps_per_call), "CVodeSetMaxNumSteps");
    check(CVodeRootInit(mem, 2, &Simulator::Impl::f_root), "CVodeRootInit");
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

void Simulator::Impl::set_root_direction() {
  int dir[2] = {0, 0};
  switch (mode) {
    case Contact::kNone:
      dir[0] = -1;
      dir[1] = +1;
      break;
    case Contact::kRest:
      dir[0] = +1;
      break;
    case Contact::kFullZip:
      dir[0] = -1;
      break;
  }
  check(CVodeSetRootDirection(cvode.get(), dir), "CVodeSetRootDirection");
}

std::array<long, 7> Simulator::Impl::counters() const {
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
void Simulator::Impl::print_stats() const {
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
void Simulator::Impl::advance_cvode(double t_end) {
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
      cvode_fresh = true;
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
    if (t_cvode <= t && is_sliver(t, tout)) {
      // A piece of the input too short for CVODE to start on (CV_TOO_CLOSE; e.g. a slew ramp
      // of a few ulps): one explicit Euler step across it, then a restart.
      sliver_step(tout);
      needs_init = true;
      continue;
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
    if ((flag == CV_ERR_FAILURE || flag == CV_CONV_FAILURE) && !cvode_fresh) {
      // The history of the steps before a kink of the input (kept across kinks: a restart at
      // every knot costs steps) can fail the error test at hmin right after it, e.g. a 1 ms
      // ramp after a long rest (CVODE at order 2-5 with ms steps). Restart from the last
      // output (t, y), at order 1, in the mode already decided; a fresh start that fails too
      // is an error.
      last_error.clear();
      needs_init = true;
      mode_decided = true;
      continue;
    }
    check(flag, "CVode");
    cvode_fresh = false;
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
}

}  // namespace hasel::sim
