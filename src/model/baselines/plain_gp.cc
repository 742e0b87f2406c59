// LfD-GP's model, which the robust baselines start from: the GP at all leverages 1.
#include <algorithm>
#include <memory>
#include <vector>

#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/robust_fit.h"
#include "model/baselines.h"
#include "model/baselines/common.h"
#include "optim/subsample.h"

namespace levgp {
namespace internal {

Eigen::RowVectorXd MedianOffset(const Eigen::MatrixXd& outputs) {
  Eigen::RowVectorXd offset = Eigen::RowVectorXd::Zero(outputs.cols());
  if (outputs.rows() == 0) return offset;
  for (Eigen::Index o = 0; o < outputs.cols(); ++o) {
    std::vector<double> column(outputs.col(o).data(), outputs.col(o).data() + outputs.rows());
    std::nth_element(column.begin(), column.begin() + column.size() / 2, column.end());
    offset[o] = column[column.size() / 2];
  }
  return offset;
}

bool PlainGp::Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                  const LearnerOptions& options, const Kernel* warm_start, std::string* error) {
  gp_.reset();
  likelihood_.reset();
  if (!CheckTrainingData(inputs, outputs, error)) return false;
  offset_ = MedianOffset(outputs);
  Eigen::MatrixXd centred = outputs.rowwise() - offset_;
  // Each output its own scale, as LeveragedGP's default; the model below is given them scaled.
  scale_ = OutputScales(centred, OutputScale::kRobust);
  centred.array().rowwise() /= scale_.array();
  const int n = static_cast<int>(inputs.rows());
  const LikelihoodOptions likelihood_options = LearnerLikelihoodOptions(options);
  Kernel kernel = options.hyperparameters;
  if (options.fit_hyperparameters)
    kernel = warm_start ? *warm_start : LearnerStartKernel(options, inputs, centred);
  if (!kernel.IsValid(static_cast<int>(inputs.cols()), error)) return false;
  likelihood_ = std::make_unique<MarginalLikelihood>(inputs, centred, kernel, Modulation::kSmooth,
                                                     likelihood_options);
  if (options.fit_hyperparameters) {
    HyperparameterFit::Summary summary;
    // The full-scale model has no hyperparameter gradient: its hyperparameters come from the exact
    // GP on the leverage methods' seeded subsample (RobustFit). Dense and sparse plain GPs keep
    // their fit on all samples (the published LfD-GP figures up to 5,000 samples).
    const int subsample = HyperparameterOptions().subsample;
    const bool ok =
        likelihood_->is_full_scale() && n > subsample
            ? FitHyperparametersOnRows(likelihood_.get(), likelihood_options,
                                       HyperparameterSubsample(n, subsample, options.seed),
                                       Eigen::VectorXd::Ones(n), HyperparameterFit::Options(),
                                       &kernel, &summary)
            : HyperparameterFit().Fit(likelihood_.get(), Eigen::VectorXd::Ones(n), &kernel,
                                      &summary);
    if (!ok) {
      likelihood_.reset();
      return Fail(error, "hyperparameter fit: " + summary.message);
    }
  }
  LeveragedGP::Options gp_options;
  // Centred and scaled here, so that the likelihood above sees the same Y.
  gp_options.model.centre_outputs = false;
  gp_options.model.output_scale = OutputScale::kShared;
  gp_options.likelihood = likelihood_options;
  gp_options.seed = options.seed;
  auto gp = std::make_unique<LeveragedGP>(kernel, gp_options);
  if (!gp->Condition(inputs, centred, Eigen::VectorXd::Ones(n), error)) {
    likelihood_.reset();
    return false;
  }
  gp_ = std::move(gp);
  return true;
}

bool PlainGp::Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
                      Eigen::MatrixXd* noisy_variance, std::string* error) const {
  if (!gp_) return Fail(error, "the model is not fitted (call Fit first)");
  Prediction prediction;
  if (noisy_variance ? !gp_->Predict(test_inputs, &prediction, error)
                     : !gp_->PredictMean(test_inputs, &prediction.mean, error))
    return false;
  *mean = (prediction.mean.array().rowwise() * scale_.array()).matrix().rowwise() + offset_;
  if (noisy_variance)
    *noisy_variance =
        (prediction.noisy_variance.array().rowwise() * scale_.array().square()).matrix();
  return true;
}

bool PlainGp::LeaveOneOut(Eigen::MatrixXd* standardized, std::string* error) {
  if (!likelihood_) return Fail(error, "the model is not fitted (call Fit first)");
  return LeaveOneOutResiduals(likelihood_.get(), Eigen::VectorXd::Ones(likelihood_->num_samples()),
                              standardized, error);
}

}  // namespace internal
}  // namespace levgp
