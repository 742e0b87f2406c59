// The nearest-neighbour (Vecchia) approximation of the leveraged GP's log marginal likelihood:
//   L ~= sum_p log N(y_i; mu_p, v_p),  i = order[p],
// where sample i is conditioned on its m nearest samples earlier in the ordering (N(p),
// maxmin_order.h) under the leveraged kernel M(g_i, g_j) k(x_i, x_j) + w2 [i = j]. With m >= n - 1
// it is the exact L of Eq. (4). Each term is a local Gaussian on S = N(p) + {i} (i last):
//   log p(y_i | y_N) = log N(y_S; Sigma_S) - log N(y_N; Sigma_N),
// so dL/dtheta = 1/2 sum_p tr(W_p dSigma_S / dtheta) with
//   W_p = sum_o [(r_o / v)(a_o u^T + u a_o^T) + (r_o^2 / v^2) u u^T] - (m_out / v) u u^T,
// u = [-Sigma_N^-1 c; 1], a_o = [Sigma_N^-1 y_N,o; 0], r_o = y_i,o - mu_o (the Schur complement
// of Sigma_S). The leverage gradient is the same trace with dSigma / dg_k non-zero in row and
// column k (Eq. 8's structure, locally). O(n m^3) work, OpenMP over samples, no global matrix.
#ifndef LEVGP_LIKELIHOOD_VECCHIA_LIKELIHOOD_H_
#define LEVGP_LIKELIHOOD_VECCHIA_LIKELIHOOD_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/maxmin_order.h"
#include "levgp/likelihood/likelihood.h"

namespace levgp {

/// The conditioning of a VecchiaLikelihood.
struct LEVGP_EXPORT VecchiaOptions {
  /// Neighbours each sample is conditioned on (m). The likelihood's error falls fast with m under
  /// the max-min ordering, and its cost grows as m^2 (pairs) to m^3 (factorisations). On Walker
  /// Lake's cloud gaps (55,050 samples, docs/sparse_accuracy.md) m = 10, 15, 30 fitted kernels that
  /// predicted at RMSE 115.6, 115.0, 115.4, in 10.6, 18.9 and 60.0 s of robust fit.
  int neighbours = 15;
  /// Training neighbours each prediction is kriged from (VecchiaPredictor): more than the
  /// likelihood's, since a point inside a gap has no close neighbour and draws on the ring around
  /// it. Walker Lake's cloud gaps (docs/sparse_accuracy.md): RMSE 119.4 at 60, 117.4 at 100,
  /// 115.8 at 200, 115.5 at 300, for 1.5, 5.6 and 14 s per 23,000 points on 2 cores.
  int prediction_neighbours = 200;
  VecchiaOrdering ordering = VecchiaOrdering::kMaxMin;
  /// Seed of VecchiaOrdering::kRandom.
  std::uint64_t seed = 1;
  /// OpenMP threads over samples; 0 = the OpenMP default. Results are the same to the bit for
  /// every count (blocks of fixed size, their sums added in block order).
  int threads = 0;
  /// Under an MpiSession of more than one rank (mpi_session.h), each rank evaluates a contiguous
  /// share of the conditionals (and VecchiaPredictor a share of the points); the result is the
  /// same to the bit as one process. False: rank 0 computes alone.
  bool spread_over_ranks = true;
  /// Polled between blocks of samples; once true, Evaluate fails with kCancelledMessage.
  std::function<bool()> should_stop;

  bool IsValid(std::string* error) const;
};

class LEVGP_EXPORT VecchiaLikelihood : public Likelihood {
 public:
  /// inputs n x d, outputs n x m (copied; the prior mean is zero: centre them first). The ordering
  /// and the neighbour sets are made here, in the kernel's ARD-scaled inputs, and kept through
  /// SetKernel (so that a hyperparameter fit sees one smooth function) until Reorder.
  VecchiaLikelihood(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                    const Kernel& kernel, Modulation modulation,
                    const VecchiaOptions& options = VecchiaOptions());

  bool Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                bool want_hyper_gradient, LikelihoodEvaluation* result,
                std::string* error) override;
  /// Takes any valid kernel of the inputs' dimension; the neighbour sets stay (Reorder).
  bool SetKernel(const Kernel& kernel, std::string* error = nullptr) override;
  const Kernel& kernel() const override { return kernel_; }
  const Eigen::MatrixXd& inputs() const override { return inputs_; }
  const Eigen::MatrixXd& outputs() const override { return outputs_; }
  int num_samples() const override { return static_cast<int>(inputs_.rows()); }
  bool StopRequested() const override;

  /// Makes the ordering and the neighbour sets again in the current kernel's scaled inputs.
  void Reorder();
  const NeighbourSets& neighbour_sets() const { return sets_; }
  Modulation modulation() const { return modulation_; }
  const VecchiaOptions& options() const { return options_; }
  int evaluations() const { return evaluations_; }

 private:
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd points_;  ///< d x n: each sample's coordinates contiguous, as Kernel reads them.
  Eigen::MatrixXd outputs_;
  Kernel kernel_;
  Modulation modulation_;
  VecchiaOptions options_;
  NeighbourSets sets_;
  int evaluations_ = 0;
  /// Names the data and neighbour sets for the ranks, which keep the last ones they were sent.
  int problem_id_ = -1;
};

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_VECCHIA_LIKELIHOOD_H_
