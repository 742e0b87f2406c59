// One interface for every method the experiments compare (the paper's and the baselines), so that
// each experiment runs all of them the same way.
#ifndef LEVGP_MODEL_LEARNER_H_
#define LEVGP_MODEL_LEARNER_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// A regression method as the experiments run it: Fit, Predict, and a per-sample trust.
class LEVGP_EXPORT Learner {
 public:
  virtual ~Learner() = default;
  /// The method's name as the experiments print it ("RLfD-l1", "LfD-GP", ...).
  virtual std::string name() const = 0;
  /// Fits on inputs (n x d) and outputs (n x m). groups: empty, or one id per sample (the
  /// demonstration it belongs to), used by methods that tie leverages per demonstration.
  virtual bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                   const std::vector<int>& groups, std::string* error) = 0;
  /// Predicted mean (n* x m) at test inputs.
  virtual bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
                       std::string* error) const = 0;
  /// Per-sample trust in [0, 1] after Fit: the leverage for leverage methods, the inlier indicator
  /// for trimming and relevance pursuit, ones for methods without one.
  virtual Eigen::VectorXd leverage() const = 0;
};

/// Settings shared by every method of MakeLearner.
struct LEVGP_EXPORT LearnerOptions {
  KernelType kernel = KernelType::kSquaredExponential;
  /// Fit kernel hyperparameters by maximum marginal likelihood (from InitialKernel); when false,
  /// `hyperparameters` is used as given.
  bool fit_hyperparameters = true;
  Kernel hyperparameters = Kernel::SquaredExponential(1.0, 0.01, 0.01);
  /// With fit_hyperparameters: one length scale per input column (ARD), fitted from 1 each.
  /// Off by default; the navigation experiment turns it on (heading and position differ in
  /// relevance: docs/experiments.md).
  bool ard = false;
  /// lambda of the leverage methods; 0 means each method's library default.
  double lambda = 0.0;
  /// Largest k tried by LfD-kNN's cross-validation.
  int knn_max_k = 20;
  /// Student-t degrees of freedom of LfD-RGP.
  double student_t_dof = 4.0;
  /// The full-scale model above 5,000 samples (every GP-based method). The library's default
  /// suits 2-D fields; the navigation experiment widens the taper for its 4-D policy features
  /// (docs/experiments.md).
  FullScaleOptions full_scale;
  /// The leverage methods' solver (RLfD-*, LeveragedGP's LikelihoodOptions::solver): auto by
  /// default, or e.g. kVecchia to compare the nearest-neighbour model on the same runs. The plain
  /// GP baselines (LfD-GP, LfD-Ref) keep their own (auto).
  SolverType solver = SolverType::kAuto;
  /// OpenMP threads inside one learner (experiments parallelise over runs instead).
  int threads = 1;
  std::uint64_t seed = 1;
  /// Cancellation of Fit (LeveragedGP::Options::should_stop and the likelihood's, so the GP-based
  /// baselines stop too; the failed Fit's error then says "cancelled"). The experiments call it
  /// from their worker threads, so it must be thread-safe (a std::atomic<bool> read). Empty: never.
  std::function<bool()> should_stop;
};

/// Every method name MakeLearner knows, in the order the experiments report them.
LEVGP_EXPORT std::vector<std::string> LearnerNames();

/// Creates the named method; nullptr and *error for an unknown name.
LEVGP_EXPORT std::unique_ptr<Learner> MakeLearner(const std::string& name,
                                                  const LearnerOptions& options,
                                                  std::string* error);

}  // namespace levgp

#endif  // LEVGP_MODEL_LEARNER_H_
