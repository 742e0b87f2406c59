#include "levgp/optim/vecchia_fit.h"

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "levgp/experiments/field.h"
#include "levgp/likelihood/vecchia_likelihood.h"

namespace levgp {
namespace {

FieldProblem Field(int n, double rate, std::uint64_t seed) {
  FieldOptions options;
  options.sensors = n;
  options.outlier_rate = rate;
  options.noise_sd = 0.05;
  options.seed = seed;
  return MakeFieldProblem(options);
}

// The robust fit of a field from `kernel`, with 15 likelihood neighbours.
struct FitResult {
  Kernel kernel;
  Eigen::VectorXd leverage;
  VecchiaFit::Summary summary;
};

FitResult FitField(const FieldProblem& p, Kernel kernel, VecchiaFit::Options options = {}) {
  options.vecchia.neighbours = 15;
  FitResult result{kernel, {}, {}};
  EXPECT_TRUE(VecchiaFit(options).Fit(p.inputs, p.outputs, Modulation::kSmooth, &result.kernel,
                                      &result.leverage, &result.summary))
      << result.summary.message;
  return result;
}

// Gross errors (sensors that read another field) are flagged, clean samples are not, and the
// kernel is the inliers' own: refitting on the final inliers alone does not move it.
TEST(VecchiaFitTest, FlagsTheOutliersAndKeepsTheInliersOwnKernel) {
  const FieldProblem p = Field(3000, 0.1, 7);
  const FitResult fit = FitField(p, Kernel::Matern(1.0, 0.01, 0.1, 2));
  const Kernel& kernel = fit.kernel;
  const Eigen::VectorXd& leverage = fit.leverage;
  const VecchiaFit::Summary& summary = fit.summary;
  double recall = 0.0, precision = 0.0;
  DetectionScores(leverage, p.is_outlier, 0.5, &recall, &precision);
  // Some sensors of the other field read values close to this one's: those cannot be told apart.
  EXPECT_GT(recall, 0.8) << summary.BriefReport();
  EXPECT_GT(precision, 0.95) << summary.BriefReport();
  EXPECT_TRUE(summary.converged);
  EXPECT_EQ(summary.flagged, static_cast<int>((leverage.array() == 0.0).count()));
  // The noise is the clean sensors' (sd 0.05), not inflated by the outliers (whose spread is the
  // field's, about 1).
  EXPECT_LT(kernel.noise_variance(), 4 * 0.0025);
  std::vector<int> rows;
  for (int i = 0; i < 3000; ++i)
    if (leverage[i] == 1.0) rows.push_back(i);
  Eigen::MatrixXd x(rows.size(), 2), y(rows.size(), 1);
  for (size_t r = 0; r < rows.size(); ++r) {
    x.row(r) = p.inputs.row(rows[r]);
    y.row(r) = p.outputs.row(rows[r]);
  }
  VecchiaOptions vecchia;
  vecchia.neighbours = 15;
  VecchiaLikelihood inliers(x, y, kernel, Modulation::kSmooth, vecchia);
  Kernel refitted = kernel;
  HyperparameterFit::Summary refit;
  ASSERT_TRUE(
      HyperparameterFit().Fit(&inliers, Eigen::VectorXd::Ones(rows.size()), &refitted, &refit));
  EXPECT_LT((refitted.LogHyperparameters() - kernel.LogHyperparameters()).lpNorm<Eigen::Infinity>(),
            1e-3);
}

TEST(VecchiaFitTest, CleanFieldIsHardlyFlagged) {
  const FitResult fit = FitField(Field(3000, 0.0, 8), Kernel::Matern(1.0, 0.01, 0.1, 2));
  EXPECT_LE(fit.summary.flagged, 30) << fit.summary.BriefReport();  // at most 1 %
}

// Blocked cross-validation prefers the kernel family the field was drawn from over a rougher one
// on smooth data.
TEST(VecchiaFitTest, CrossValidationChoosesASmoothKernelForASmoothField) {
  VecchiaFit::Options options;
  options.kernel_candidates = {Kernel::Matern(1.0, 1.0, 1.0, 0),
                               Kernel::SquaredExponential(1.0, 1.0, 1.0)};
  const FitResult fit = FitField(Field(2500, 0.0, 9), Kernel::Matern(1.0, 0.01, 0.1, 0), options);
  ASSERT_EQ(fit.summary.kernel_scores.size(), 2u);
  EXPECT_GT(fit.summary.cv_held_out, 50);
  EXPECT_EQ(fit.kernel.Name(), "se");
  EXPECT_LT(fit.summary.kernel_scores[1].crps, fit.summary.kernel_scores[0].crps);
}

TEST(VecchiaFitTest, RefusesBadOptions) {
  VecchiaFit::Options options;
  options.residual_neighbours = 0;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("residual_neighbours"), std::string::npos);
}

}  // namespace
}  // namespace levgp
