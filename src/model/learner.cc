// The experiments' methods behind one interface (docs/baselines.md).
//
// The leverage methods (RLfD-*) and the plain GP (LfD-GP) live here; the other baselines in
// src/model/baselines/. "LfD-Ref" is not a method of its own: it is LfD-GP, fitted by the
// experiment on the clean subset of the data only (the reference an oracle would reach);
// MakeLearner("LfD-Ref") returns an LfD-GP under that name so that experiments can report it.
#include "levgp/model/learner.h"

#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "model/baselines.h"

namespace levgp {
namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

// RLfD-*: LeveragedGP fits leverages (and hyperparameters when asked).
class LeveragedLearner : public Learner {
 public:
  LeveragedLearner(std::string name, const LearnerOptions& options,
                   const LeveragedGP::Options& gp_options, bool ties_groups)
      : name_(std::move(name)),
        options_(options),
        gp_options_(gp_options),
        ties_groups_(ties_groups) {}

  std::string name() const override { return name_; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& groups, std::string* error) override {
    gp_.reset();
    if (!internal::CheckTrainingData(inputs, outputs, error)) return false;
    if (ties_groups_ && !groups.empty() && groups.size() != static_cast<size_t>(inputs.rows()))
      return Fail(error, "groups need one id per sample");
    const Kernel kernel = options_.fit_hyperparameters
                              ? internal::LearnerStartKernel(options_, inputs, outputs)
                              : options_.hyperparameters;
    auto gp = std::make_unique<LeveragedGP>(kernel, gp_options_);
    LeveragedGP::Summary summary;
    if (!gp->Fit(inputs, outputs, &summary, Eigen::VectorXd(),
                 ties_groups_ ? groups : std::vector<int>()))
      return Fail(error, name_ + ": " + summary.message);
    gp_ = std::move(gp);
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!gp_) return Fail(error, "the model is not fitted (call Fit first)");
    return gp_->PredictMean(test_inputs, mean, error);
  }

  Eigen::VectorXd leverage() const override { return gp_ ? gp_->leverage() : Eigen::VectorXd(); }

 private:
  std::string name_;
  LearnerOptions options_;
  LeveragedGP::Options gp_options_;
  bool ties_groups_;
  std::unique_ptr<LeveragedGP> gp_;
};

// LfD-GP (and LfD-Ref): the plain GP on all the data it is given.
class PlainGpLearner : public Learner {
 public:
  PlainGpLearner(std::string name, const LearnerOptions& options)
      : name_(std::move(name)), options_(options) {}
  std::string name() const override { return name_; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    num_samples_ = 0;
    if (!gp_.Fit(inputs, outputs, options_, nullptr, error)) return false;
    num_samples_ = static_cast<int>(inputs.rows());
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    return gp_.Predict(test_inputs, mean, nullptr, error);
  }

  Eigen::VectorXd leverage() const override { return Eigen::VectorXd::Ones(num_samples_); }

 private:
  std::string name_;
  LearnerOptions options_;
  internal::PlainGp gp_;
  int num_samples_ = 0;
};

LeveragedGP::Options BaseOptions(const LearnerOptions& options) {
  LeveragedGP::Options gp_options;
  gp_options.likelihood = internal::LearnerLikelihoodOptions(options);
  gp_options.likelihood.solver = options.solver;
  gp_options.seed = options.seed;
  gp_options.hyperparameters.fit = options.fit_hyperparameters;
  gp_options.should_stop = options.should_stop;
  return gp_options;
}

std::unique_ptr<Learner> MakeProximal(const std::string& name, Regularizer regularizer,
                                      const LearnerOptions& options) {
  LeveragedGP::Options gp_options = BaseOptions(options);
  gp_options.search.method = FitMethod::kProximal;
  gp_options.search.start = StartRule::kResidual;
  gp_options.search.penalty.regularizer = regularizer;
  // The paper's comparisons ran PLM at lambda 1 (its default until 24 December 2026), and the
  // experiments' documented figures are of that weight.
  gp_options.search.penalty.lambda = options.lambda > 0.0 ? options.lambda : 1.0;
  return std::make_unique<LeveragedLearner>(name, options, gp_options, /*ties_groups=*/true);
}

}  // namespace

std::vector<std::string> LearnerNames() {
  return {"RLfD-bin", "RLfD-l1", "RLfD-l2",  "RLfD-No", "LfD-GP",
          "LfD-kNN",  "LfD-RGP", "LfD-Trim", "RRP",     "LfD-Ref"};
}

std::unique_ptr<Learner> MakeLearner(const std::string& name, const LearnerOptions& options,
                                     std::string* error) {
  if (name == "RLfD-bin") {
    // The library default, with leverages tied per group (trajectory): the robust start trims and
    // flags whole trajectories, and the tied flip search refines them where there is one.
    LeveragedGP::Options gp_options = BaseOptions(options);
    gp_options.search.method = FitMethod::kBinary;
    if (options.lambda > 0.0) gp_options.search.penalty.lambda = options.lambda;
    return std::make_unique<LeveragedLearner>(name, options, gp_options, /*ties_groups=*/true);
  }
  if (name == "RLfD-l1") return MakeProximal(name, Regularizer::kL1, options);
  if (name == "RLfD-l2") return MakeProximal(name, Regularizer::kL2, options);
  if (name == "RLfD-No") return MakeProximal(name, Regularizer::kNone, options);
  if (name == "LfD-GP" || name == "LfD-Ref") return std::make_unique<PlainGpLearner>(name, options);
  if (name == "LfD-kNN") return internal::MakeKnnLearner(options);
  if (name == "LfD-RGP") return internal::MakeStudentTLearner(options);
  if (name == "LfD-Trim") return internal::MakeTrimmingLearner(options);
  if (name == "RRP") return internal::MakeRelevancePursuitLearner(options);
  if (error) {
    std::string known;
    for (const std::string& n : LearnerNames()) known += (known.empty() ? "" : ", ") + n;
    *error = "unknown learner '" + name + "' (known: " + known + ")";
  }
  return nullptr;
}

}  // namespace levgp
