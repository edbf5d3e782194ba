// CVODE's pieces for the simulator (internal): RAII owners of the SUNDIALS objects and the
// block linear solver of CVODE's Newton system.
#pragma once

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <Eigen/Dense>
#include <array>
#include <memory>
#include <type_traits>

namespace hasel::sim::detail {

/// Largest state (the model with effects, see simulator_impl.hpp).
constexpr int kMaxStates = 13;

// RAII owners of SUNDIALS objects.
struct ContextDeleter {
  void operator()(SUNContext c) const { SUNContext_Free(&c); }
};
struct VectorDeleter {
  void operator()(N_Vector v) const { N_VDestroy(v); }
};
struct MatrixDeleter {
  void operator()(SUNMatrix m) const { SUNMatDestroy(m); }
};
struct SolverDeleter {
  void operator()(SUNLinearSolver s) const { SUNLinSolFree(s); }
};
struct CvodeDeleter {
  void operator()(void* mem) const { CVodeFree(&mem); }
};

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
  std::array<int, kMaxStates> dyn{}, quad{};  // dynamic / quadrature state indices
  bool use_dense = false;
  Eigen::PartialPivLU<Eigen::Matrix<double, 3, 3>> lu3;  // M_dd of the nominal model
  Eigen::PartialPivLU<Eigen::Matrix<double, 6, 6>> lu6;  // M_dd with effects
  Eigen::Matrix<double, kMaxStates, kMaxD> mqd;          // M_qd (rows: quadratures)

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
    if (b.nd == 3)
      b.solve_fixed<3>(b.lu3, rhs, out);
    else
      b.solve_fixed<6>(b.lu6, rhs, out);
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

}  // namespace hasel::sim::detail
