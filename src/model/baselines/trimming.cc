// LfD-Trim: iterative trimming, the plain GP refitted without the samples whose standardised
// residual exceeds 3 (docs/baselines.md).
#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "model/baselines.h"
#include "model/baselines/common.h"
#include "optim/subsample.h"

namespace levgp {
namespace internal {
namespace {

class TrimmingLearner : public Learner {
 public:
  explicit TrimmingLearner(const LearnerOptions& options) : options_(options) {}
  std::string name() const override { return "LfD-Trim"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    gp_ = PlainGp();
    if (!CheckTrainingData(inputs, outputs, error)) return false;
    const int n = static_cast<int>(inputs.rows());
    constexpr double kThreshold = 3.0;
    constexpr int kMaxRounds = 20;
    const int min_kept = (n + 1) / 2;
    std::vector<bool> kept(n, true);
    rounds_ = 0;
    for (int round = 0; round < kMaxRounds; ++round) {
      std::vector<int> inside, outside;
      for (int i = 0; i < n; ++i) (kept[i] ? inside : outside).push_back(i);
      PlainGp gp;
      const Kernel previous = gp_.is_fitted() ? gp_.kernel() : options_.hyperparameters;
      if (!gp.Fit(SelectRows(inputs, inside), SelectRows(outputs, inside), options_,
                  gp_.is_fitted() ? &previous : nullptr, error))
        return false;
      gp_ = std::move(gp);
      kept_ = kept;
      rounds_ = round + 1;
      // Standardised residuals: leave-one-out for the kept samples, the ordinary noisy predictive
      // for the removed ones. One score per sample: the root mean square over outputs.
      Eigen::VectorXd score(n);
      Eigen::MatrixXd loo;
      if (!gp_.LeaveOneOut(&loo, error)) return false;
      for (size_t r = 0; r < inside.size(); ++r)
        score[inside[r]] =
            std::sqrt(loo.row(static_cast<Eigen::Index>(r)).squaredNorm() / loo.cols());
      if (!outside.empty()) {
        Eigen::MatrixXd mean, variance;
        if (!gp_.Predict(SelectRows(inputs, outside), &mean, &variance, error)) return false;
        for (size_t r = 0; r < outside.size(); ++r) {
          const auto row = static_cast<Eigen::Index>(r);
          score[outside[r]] =
              std::sqrt(((outputs.row(outside[r]) - mean.row(row)).array().square() /
                         variance.row(row).array())
                            .sum() /
                        static_cast<double>(outputs.cols()));
        }
      }
      std::vector<bool> next(n);
      int count = 0;
      for (int i = 0; i < n; ++i) count += (next[i] = score[i] <= kThreshold);
      if (count < min_kept) {
        // Never drop more than half: keep the min_kept best-explained samples.
        std::vector<int> order(n);
        std::iota(order.begin(), order.end(), 0);
        std::stable_sort(order.begin(), order.end(),
                         [&score](int a, int b) { return score[a] < score[b]; });
        std::fill(next.begin(), next.end(), false);
        for (int r = 0; r < min_kept; ++r) next[order[r]] = true;
      }
      if (next == kept) break;
      kept = next;
    }
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!gp_.is_fitted()) return Fail(error, "the model is not fitted (call Fit first)");
    return gp_.Predict(test_inputs, mean, nullptr, error);
  }

  Eigen::VectorXd leverage() const override {
    Eigen::VectorXd g(static_cast<Eigen::Index>(kept_.size()));
    for (size_t i = 0; i < kept_.size(); ++i)
      g[static_cast<Eigen::Index>(i)] = kept_[i] ? 1.0 : 0.0;
    return g;
  }

 private:
  LearnerOptions options_;
  PlainGp gp_;
  std::vector<bool> kept_;
  int rounds_ = 0;
};

}  // namespace

std::unique_ptr<Learner> MakeTrimmingLearner(const LearnerOptions& options) {
  return std::make_unique<TrimmingLearner>(options);
}

}  // namespace internal
}  // namespace levgp
