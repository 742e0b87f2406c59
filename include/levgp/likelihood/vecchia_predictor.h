// Prediction of the nearest-neighbour GP: each test point (leverage 1) is kriged from its m nearest
// training samples under the leveraged kernel, mean c^T Sigma_N^-1 y_N and latent variance
// k(x*, x*) - c^T Sigma_N^-1 c with c_j = M(1, g_j) k(x*, x_j), Sigma_N = M(g_i, g_j) k + w2 I.
// No global factorisation: a k-d tree, then one small Cholesky per point, in parallel. Samples at
// leverage 0 are left out of the tree (M(1, 0) = 0 under both modulations: they carry nothing).
#ifndef LEVGP_LIKELIHOOD_VECCHIA_PREDICTOR_H_
#define LEVGP_LIKELIHOOD_VECCHIA_PREDICTOR_H_

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/neighbour_search.h"

namespace levgp {

class LEVGP_EXPORT VecchiaPredictor {
 public:
  /// inputs n x d, outputs n x m (centred as the likelihood saw them), leverages n. Builds the
  /// tree of the samples whose leverage is not 0, in the kernel's scaled inputs.
  VecchiaPredictor(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                   const Eigen::VectorXd& leverage, const Kernel& kernel, Modulation modulation,
                   int neighbours, int threads = 0);
  ~VecchiaPredictor();

  /// Mean (q x m) and latent variance (q; null: not computed) at `test` (q x d). `exclude`
  /// (empty, or q ids or -1): the training rows of that id may not condition that point
  /// (leave-one-out residuals of the training samples themselves). A row's id is its index, or its
  /// group with set_groups (leave-group-out). False with *error when a local covariance is
  /// not positive definite (its row in *failed_point, when given) or should_stop asked. Under an
  /// MpiSession of more than one rank each rank predicts a contiguous share of the points (the
  /// same bits as one process), unless set_spread_over_ranks(false).
  bool Predict(const Eigen::MatrixXd& test, const std::vector<int>& exclude, Eigen::MatrixXd* mean,
               Eigen::VectorXd* variance, std::string* error,
               const std::function<bool()>& should_stop = {}, int* failed_point = nullptr) const;
  void set_spread_over_ranks(bool spread) { spread_over_ranks_ = spread; }
  /// One non-negative group id per training row: `exclude` then names groups, not rows, and each
  /// prediction asks the tree for max_group_size more candidates.
  void set_groups(std::vector<int> groups);
  int neighbours() const { return neighbours_; }
  /// Samples that can condition a prediction (leverage not 0).
  int num_conditioning() const { return static_cast<int>(rows_.size()); }

 private:
  /// M(g_i, g_j) and M(1, g_j): 1 at unit leverages without a cosine per pair (the robust fit's
  /// residual passes krige every sample from 60 neighbours).
  double PairModulation(int i, int j) const {
    return unit_leverage_ ? 1.0 : Modulate(modulation_, leverage_[i], leverage_[j]);
  }
  double ToTest(int j) const {
    return unit_leverage_ ? 1.0 : Modulate(modulation_, 1.0, leverage_[j]);
  }

  /// Predict on this process alone; `exclude` already checked by Predict.
  bool PredictHere(const Eigen::MatrixXd& test, const std::vector<int>& exclude,
                   Eigen::MatrixXd* mean, Eigen::VectorXd* variance, std::string* error,
                   const std::function<bool()>& should_stop, int* failed_point) const;

  Eigen::MatrixXd points_;  ///< d x n, the inputs as given (the tree holds the scaled ones).
  Eigen::MatrixXd outputs_;
  Eigen::VectorXd leverage_;
  Kernel kernel_;
  Modulation modulation_;
  int neighbours_;
  int threads_;
  std::vector<int> rows_;    ///< Training rows in the tree, by tree index.
  std::vector<int> groups_;  ///< Empty: a row's id is its index.
  /// Every conditioning sample at leverage 1 (M = 1 for every pair, under both modulations).
  bool unit_leverage_ = true;
  int max_group_size_ = 1;
  std::unique_ptr<RadiusSearch> tree_;
  bool spread_over_ranks_ = true;
};

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_VECCHIA_PREDICTOR_H_
