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

// Gross errors (sensors that read another field) are flagged, clean samples are not, and the
// kernel is the inliers' own: refitting on the final inliers alone does not move it.
TEST(VecchiaFitTest, FlagsTheOutliersAndKeepsTheInliersOwnKernel) {
  const FieldProblem p = Field(3000, 0.1, 7);
  VecchiaFit::Options options;
  options.vecchia.neighbours = 15;
  Kernel kernel = Kernel::Matern(1.0, 0.01, 0.1, 2);
  Eigen::VectorXd leverage;
  VecchiaFit::Summary summary;
  ASSERT_TRUE(VecchiaFit(options).Fit(p.inputs, p.outputs, Modulation::kSmooth, &kernel, &leverage,
                                      &summary))
      << summary.message;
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
  VecchiaLikelihood inliers(x, y, kernel, Modulation::kSmooth, options.vecchia);
  Kernel refitted = kernel;
  HyperparameterFit::Summary fit;
  ASSERT_TRUE(HyperparameterFit().Fit(&inliers, Eigen::VectorXd::Ones(rows.size()), &refitted, &fit));
  EXPECT_LT((refitted.LogHyperparameters() - kernel.LogHyperparameters()).lpNorm<Eigen::Infinity>(),
            1e-3);
}

TEST(VecchiaFitTest, CleanFieldIsHardlyFlagged) {
  const FieldProblem p = Field(3000, 0.0, 8);
  VecchiaFit::Options options;
  options.vecchia.neighbours = 15;
  Kernel kernel = Kernel::Matern(1.0, 0.01, 0.1, 2);
  Eigen::VectorXd leverage;
  VecchiaFit::Summary summary;
  ASSERT_TRUE(VecchiaFit(options).Fit(p.inputs, p.outputs, Modulation::kSmooth, &kernel, &leverage,
                                      &summary))
      << summary.message;
  EXPECT_LE(summary.flagged, 30) << summary.BriefReport();  // at most 1 %
}

// Blocked cross-validation prefers the kernel family the field was drawn from over a rougher one
// on smooth data.
TEST(VecchiaFitTest, CrossValidationChoosesASmoothKernelForASmoothField) {
  const FieldProblem p = Field(2500, 0.0, 9);
  VecchiaFit::Options options;
  options.vecchia.neighbours = 15;
  options.kernel_candidates = {Kernel::Matern(1.0, 1.0, 1.0, 0),
                               Kernel::SquaredExponential(1.0, 1.0, 1.0)};
  Kernel kernel = Kernel::Matern(1.0, 0.01, 0.1, 0);
  Eigen::VectorXd leverage;
  VecchiaFit::Summary summary;
  ASSERT_TRUE(VecchiaFit(options).Fit(p.inputs, p.outputs, Modulation::kSmooth, &kernel, &leverage,
                                      &summary))
      << summary.message;
  ASSERT_EQ(summary.kernel_scores.size(), 2u);
  EXPECT_GT(summary.cv_held_out, 50);
  EXPECT_EQ(kernel.Name(), "se");
  EXPECT_LT(summary.kernel_scores[1].crps, summary.kernel_scores[0].crps);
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
