// The private pieces more than one baseline learner uses (the learners of src/model/baselines/).
// What learner.cc and the tests need as well is declared in model/baselines.h.
#ifndef LEVGP_SRC_MODEL_BASELINES_COMMON_H_
#define LEVGP_SRC_MODEL_BASELINES_COMMON_H_

#include <Eigen/Core>
#include <string>

#include "levgp/kernels/kernel.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/model/learner.h"

namespace levgp {
namespace internal {

/// Sets *error (when given) to `what`; returns false, so that a failure is one statement.
bool Fail(std::string* error, const std::string& what);

/// Checks the test inputs of a fitted learner: `dim` columns, finite values.
bool CheckTestInputs(const Eigen::MatrixXd& test_inputs, int dim, std::string* error);

/// k_psd between test and training inputs (n* x n), the noise excluded.
Eigen::MatrixXd CrossCovariance(const Kernel& kernel, const Eigen::MatrixXd& test,
                                const Eigen::MatrixXd& train);

/// The predictive mean of a kernel learner fitted to `train`: k_psd(test, train) weights + offset
/// (weights n x m, one column per output), after the checks every learner's Predict makes (fitted,
/// test inputs of the training dimension and finite).
bool KernelMean(bool fitted, const Kernel& kernel, const Eigen::MatrixXd& train,
                const Eigen::MatrixXd& weights, const Eigen::RowVectorXd& offset,
                const Eigen::MatrixXd& test, Eigen::MatrixXd* mean, std::string* error);

/// k_psd on the training inputs (n x n, noise excluded).
Eigen::MatrixXd BaseMatrix(const Kernel& kernel, const Eigen::MatrixXd& inputs, int threads);

/// DenseCholesky of K; when K is not positive definite, retried by RetryWithJitter's schedule
/// (1e-10 ... 1e-4 times the mean of K's diagonal, a fresh copy of K each time). *error receives
/// the message of the last failed attempt.
bool FactorizeDenseWithJitter(const Eigen::MatrixXd& K, DenseCholesky* cholesky,
                              std::string* error);

/// The opening the dense robust baselines share: checked data, at most kMaxDenseBaselineSamples
/// samples, and the kernel and output offset of the plain GP on all of the data. `name` goes into
/// the error message.
bool StartFromPlainGp(const std::string& name, const Eigen::MatrixXd& inputs,
                      const Eigen::MatrixXd& outputs, const LearnerOptions& options, Kernel* kernel,
                      Eigen::RowVectorXd* offset, std::string* error);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_MODEL_BASELINES_COMMON_H_
