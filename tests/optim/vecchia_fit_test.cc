#include "levgp/optim/vecchia_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/likelihood/vecchia_predictor.h"
#include "levgp/model/leveraged_gp.h"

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

namespace levgp {
namespace {

// An intrinsic field (Brownian motion: the exponential kernel's limit of infinite range, where only
// the variogram's slope g2 / l is identified) must not run the fit into a numerical trap: the range
// stops at its bound, and kriging from the nearest neighbours there agrees with the dense GP of the
// same kernel.
TEST(VecchiaFitTest, IntrinsicFieldStaysNumericallySound) {
  const int n = 1500;
  std::mt19937_64 engine(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd x(n, 1), y(n, 1);
  double walk = 0.0;
  for (int i = 0; i < n; ++i) {
    x(i, 0) = static_cast<double>(i) / n;
    walk += std::sqrt(1.0 / n) * normal(engine);
    y(i, 0) = walk + 0.01 * normal(engine);
  }
  Eigen::MatrixXd train_x(n / 2, 1), train_y(n / 2, 1), test_x(n / 2, 1), test_y(n / 2, 1);
  for (int i = 0; i < n / 2; ++i) {
    train_x(i, 0) = x(2 * i, 0);
    train_y(i, 0) = y(2 * i, 0);
    test_x(i, 0) = x(2 * i + 1, 0);
    test_y(i, 0) = y(2 * i + 1, 0);
  }
  VecchiaFit::Options options;
  options.robust = false;
  Kernel kernel = Kernel::Matern(1.0, 0.01, 0.01, 0);
  Eigen::VectorXd leverage;
  VecchiaFit::Summary summary;
  ASSERT_TRUE(
      VecchiaFit(options).Fit(train_x, train_y, Modulation::kSmooth, &kernel, &leverage, &summary))
      << summary.message;
  EXPECT_TRUE(kernel.LogHyperparameters().allFinite());
  // The bounds (DefaultLogBounds) hold the range within 10 diameters and g2 within 100 var(y).
  const double variance_y = (train_y.array() - train_y.mean()).square().mean();
  EXPECT_LE(std::sqrt(kernel.length_scale2()), 10.0 * (1.0 + 1e-6));
  EXPECT_LE(kernel.signal_variance(), 100.0 * variance_y * (1.0 + 1e-6));
  // The far corner of those bounds, where the prototype's kriging lost its digits: the longest
  // range, the largest signal and the smallest noise the fit may reach.
  Kernel corner = Kernel::Matern(100.0 * variance_y, 100.0, 1e-8 * variance_y, 0);
  for (const Kernel& k : {kernel, corner}) {
    const VecchiaPredictor predictor(train_x, train_y, leverage, k, Modulation::kSmooth, 200);
    Eigen::MatrixXd mean;
    Eigen::VectorXd variance;
    std::string error;
    ASSERT_TRUE(predictor.Predict(test_x, {}, &mean, &variance, &error)) << error;
    LeveragedGP::Options dense_options;
    dense_options.likelihood.solver = SolverType::kDense;
    dense_options.model.centre_outputs = false;
    LeveragedGP dense(k, dense_options);
    ASSERT_TRUE(dense.Condition(train_x, train_y, leverage, &error)) << error;
    Prediction exact;
    ASSERT_TRUE(dense.Predict(test_x, &exact, &error)) << error;
    EXPECT_LT((mean - exact.mean).lpNorm<Eigen::Infinity>(), 1e-6);
    // A midpoint of a walk with steps of sd 0.026 and noise 0.01: errors of about 0.02.
    EXPECT_LT(std::sqrt((mean - test_y).squaredNorm() / (n / 2)), 0.03);
  }
}

}  // namespace
}  // namespace levgp
