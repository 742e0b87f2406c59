// The pieces the baselines share (common.h) and the learner-wide helpers of model/baselines.h.
#include "model/baselines/common.h"

#include <string>
#include <vector>

#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/factorization.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "model/baselines.h"

namespace levgp {
namespace internal {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

bool CheckTestInputs(const Eigen::MatrixXd& test_inputs, int dim, std::string* error) {
  if (test_inputs.cols() != dim) {
    return Fail(error, "test inputs have " + std::to_string(test_inputs.cols()) +
                           " columns, the model " + std::to_string(dim));
  }
  if (!test_inputs.allFinite()) return Fail(error, "test inputs contain a non-finite value");
  return true;
}

Eigen::MatrixXd CrossCovariance(const Kernel& kernel, const Eigen::MatrixXd& test,
                                const Eigen::MatrixXd& train) {
  const int d = static_cast<int>(train.cols());
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> a = test;
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> b = train;
  Eigen::MatrixXd cross(test.rows(), train.rows());
  for (Eigen::Index j = 0; j < train.rows(); ++j)
    for (Eigen::Index i = 0; i < test.rows(); ++i)
      cross(i, j) = kernel.Evaluate(a.row(i).data(), b.row(j).data(), d);
  return cross;
}

bool KernelMean(bool fitted, const Kernel& kernel, const Eigen::MatrixXd& train,
                const Eigen::MatrixXd& weights, const Eigen::RowVectorXd& offset,
                const Eigen::MatrixXd& test, Eigen::MatrixXd* mean, std::string* error) {
  if (!fitted) return Fail(error, "the model is not fitted (call Fit first)");
  if (!CheckTestInputs(test, static_cast<int>(train.cols()), error)) return false;
  *mean = (CrossCovariance(kernel, test, train) * weights).rowwise() + offset;
  return true;
}

Eigen::MatrixXd BaseMatrix(const Kernel& kernel, const Eigen::MatrixXd& inputs, int threads) {
  KernelMatrix matrix(inputs, KernelMatrix::Storage::kDense, threads);
  matrix.SetKernel(kernel);
  return matrix.dense_base();
}

bool FactorizeDenseWithJitter(const Eigen::MatrixXd& K, DenseCholesky* cholesky,
                              std::string* error) {
  // RetryWithJitter is handed a scale of 1 and its shares are multiplied by the raw mean here,
  // because it would replace a mean that is not positive and finite by 1, which these learners
  // never did. Each attempt writes its own message to *error, as before: RetryWithJitter's summary
  // would name that scale of 1. Eigen's mean reads past an empty K, which factorises at the first
  // try and needs no scale.
  const double scale = K.size() > 0 ? K.diagonal().mean() : 0.0;
  double share = 0.0;
  return RetryWithJitter(
      1.0,
      [&](double added, std::string* /*attempt_error*/) {
        if (added == 0.0) return cholesky->FactorizeDense(K, error);
        Eigen::MatrixXd jittered = K;
        jittered.diagonal().array() += added * scale;
        return cholesky->FactorizeDense(jittered, error);
      },
      &share, nullptr);
}

bool StartFromPlainGp(const std::string& name, const Eigen::MatrixXd& inputs,
                      const Eigen::MatrixXd& outputs, const LearnerOptions& options, Kernel* kernel,
                      Eigen::RowVectorXd* offset, std::string* error) {
  if (!CheckTrainingData(inputs, outputs, error)) return false;
  if (inputs.rows() > kMaxDenseBaselineSamples) {
    return Fail(error, name + " is dense-only and accepts at most " +
                           std::to_string(kMaxDenseBaselineSamples) + " samples, got " +
                           std::to_string(inputs.rows()));
  }
  PlainGp plain;
  if (!plain.Fit(inputs, outputs, options, nullptr, error)) return false;
  *kernel = plain.kernel();
  *offset = plain.offset();
  return true;
}

bool CheckTrainingData(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                       std::string* error) {
  if (inputs.rows() == 0) return Fail(error, "no training samples");
  if (inputs.cols() == 0) return Fail(error, "no input columns");
  if (outputs.cols() == 0) return Fail(error, "no output columns");
  if (inputs.rows() != outputs.rows()) {
    return Fail(error, std::to_string(inputs.rows()) + " input rows but " +
                           std::to_string(outputs.rows()) + " output rows");
  }
  if (!inputs.allFinite()) return Fail(error, "inputs contain a non-finite value");
  if (!outputs.allFinite()) return Fail(error, "outputs contain a non-finite value");
  return true;
}

LikelihoodOptions LearnerLikelihoodOptions(const LearnerOptions& options) {
  LikelihoodOptions likelihood;
  likelihood.threads = options.threads;
  likelihood.seed = options.seed;
  likelihood.full_scale = options.full_scale;
  likelihood.should_stop = options.should_stop;
  return likelihood;
}

Kernel LearnerStartKernel(const LearnerOptions& options, const Eigen::MatrixXd& inputs,
                          const Eigen::MatrixXd& outputs) {
  Kernel kernel = InitialKernel(options.kernel, inputs, outputs);
  if (options.ard) kernel.set_input_scales(std::vector<double>(inputs.cols(), 1.0));
  return kernel;
}

}  // namespace internal
}  // namespace levgp
