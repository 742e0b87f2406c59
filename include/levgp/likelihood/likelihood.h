// What every approximation of the leveraged GP's log marginal likelihood offers the optimisers:
// its value at any leverage, with the gradients in the leverages and the log hyperparameters, and
// a kernel that can be replaced. MarginalLikelihood (dense, CHOLMOD, full-scale, MUMPS) and
// VecchiaLikelihood (nearest neighbours) implement it.
#ifndef LEVGP_LIKELIHOOD_LIKELIHOOD_H_
#define LEVGP_LIKELIHOOD_LIKELIHOOD_H_

#include <Eigen/Core>
#include <string>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"

namespace levgp {

/// What one evaluation returns. Gradients are empty unless requested.
struct LEVGP_EXPORT LikelihoodEvaluation {
  double log_marginal_likelihood = 0.0;
  Eigen::VectorXd leverage_gradient;         ///< dL/dg_i, one per sample.
  Eigen::VectorXd leverage_gradient_stderr;  ///< Standard error per entry (stochastic only).
  Eigen::VectorXd log_hyper_gradient;  ///< dL/dlog(theta), order of Kernel::HyperparameterNames.
  Eigen::VectorXd log_hyper_gradient_stderr;
  double jitter = 0.0;  ///< Diagonal jitter the factorisation needed (0 if none).
};

/// The interface of a log marginal likelihood L(y | X, g, theta).
class LEVGP_EXPORT Likelihood {
 public:
  virtual ~Likelihood() = default;
  /// L at `leverage` (n values), with the requested gradients. False with a message when it cannot
  /// be computed (not positive definite even with jitter, not finite, cancelled).
  virtual bool Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                        bool want_hyper_gradient, LikelihoodEvaluation* result,
                        std::string* error) = 0;
  /// Replaces the hyperparameters; false (keeping the previous kernel) when this approximation
  /// cannot take it. Never throws.
  virtual bool SetKernel(const Kernel& kernel, std::string* error = nullptr) = 0;
  virtual const Kernel& kernel() const = 0;
  /// Whether log_hyper_gradient is available (the full-scale model has none).
  virtual bool has_hyper_gradient() const { return true; }
  /// The inputs (n x d) and outputs (n x m) the likelihood was built on, for data-driven bounds.
  virtual const Eigen::MatrixXd& inputs() const = 0;
  virtual const Eigen::MatrixXd& outputs() const = 0;
  virtual int num_samples() const = 0;
  /// A cancellation request (false when none is set).
  virtual bool StopRequested() const { return false; }
};

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_LIKELIHOOD_H_
