// The facade on the nearest-neighbour model (LikelihoodOptions::solver kVecchia).
#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/vecchia_fit.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

class LeveragedGpVecchiaTest : public testing_support::TempDirTest {
 protected:
  LeveragedGpVecchiaTest() : TempDirTest("levgp_vecchia") {}
};

TEST_F(LeveragedGpVecchiaTest, FitSaveLoadPredictsTheSame) {
  FieldOptions field;
  field.sensors = 2000;
  field.outlier_rate = 0.05;
  field.noise_sd = 0.05;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.likelihood.solver = SolverType::kVecchia;
  options.likelihood.vecchia.neighbours = 15;
  options.hyperparameters.fit = true;
  LeveragedGP gp(Kernel::Matern(1.0, 0.01, 0.1, 1), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  EXPECT_EQ(summary.solver, "vecchia");
  EXPECT_FALSE(summary.vecchia.rounds.empty());
  double recall = 0.0, precision = 0.0;
  DetectionScores(gp.leverage(), p.is_outlier, 0.5, &recall, &precision);
  // Outliers reading another field, 5 %: recall 0.80 at the clean-tail threshold 4.81 (measured).
  EXPECT_GE(recall, 0.75);
  EXPECT_GT(precision, 0.9);
  Prediction fitted;
  std::string error;
  ASSERT_TRUE(gp.Predict(p.grid_inputs, &fitted, &error)) << error;
  EXPECT_LT(Rmse(fitted.mean.col(0), p.grid_truth), 0.1);
  EXPECT_TRUE((fitted.noisy_variance.array() > fitted.variance.array()).all());
  Eigen::MatrixXd covariance;
  EXPECT_FALSE(gp.PredictCovariance(p.grid_inputs.topRows(3), &covariance, &error));
  EXPECT_NE(error.find("vecchia"), std::string::npos) << error;

  const std::string path = Path("model.json");
  ASSERT_TRUE(SaveModel(gp, ModelMetadata(), path, &error)) << error;
  std::unique_ptr<LeveragedGP> loaded;
  ModelMetadata meta;
  ASSERT_TRUE(LoadModel(path, &loaded, &meta, &error)) << error;
  EXPECT_EQ(loaded->options().likelihood.solver, SolverType::kVecchia);
  Prediction again;
  ASSERT_TRUE(loaded->Predict(p.grid_inputs, &again, &error)) << error;
  EXPECT_EQ((again.mean - fitted.mean).lpNorm<Eigen::Infinity>(), 0.0);
  EXPECT_EQ((again.variance - fitted.variance).lpNorm<Eigen::Infinity>(), 0.0);
}

// Tied samples (groups: a demonstration, a sensor cluster) are flagged or kept whole, and a bad
// group is scored with itself left out: a cluster offset together predicts itself under
// leave-one-out, never under leave-group-out.
TEST_F(LeveragedGpVecchiaTest, FlagsWholeGroupsLeftOutTogether) {
  FieldOptions field;
  field.sensors = 3000;
  field.outlier_rate = 0.0;
  field.noise_sd = 0.05;
  field.seed = 6;
  FieldProblem p = MakeFieldProblem(field);
  // 15 x 15 cells of the unit square, about 13 sensors each; every 10th cell reads 1.0 high.
  std::vector<int> groups(3000);
  std::vector<bool> bad(3000);
  for (int i = 0; i < 3000; ++i) {
    const int cx = std::min(14, static_cast<int>(p.inputs(i, 0) * 15));
    const int cy = std::min(14, static_cast<int>(p.inputs(i, 1) * 15));
    groups[i] = 15 * cx + cy;
    bad[i] = groups[i] % 10 == 3;
    if (bad[i]) p.outputs(i, 0) += 1.0;
  }
  LeveragedGP::Options options;
  options.likelihood.solver = SolverType::kVecchia;
  options.hyperparameters.fit = true;
  LeveragedGP gp(Kernel::Matern(1.0, 0.01, 0.1, 2), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(p.inputs, p.outputs, &summary, Eigen::VectorXd(), groups)) << summary.message;
  std::vector<double> group_leverage(225, -1.0);
  int wrong = 0;
  for (int i = 0; i < 3000; ++i) {
    const double g = gp.leverage()[i];
    if (group_leverage[groups[i]] < 0.0) group_leverage[groups[i]] = g;
    EXPECT_EQ(g, group_leverage[groups[i]]) << "group " << groups[i] << " split";
    wrong += (g == 0.0) != bad[i];
  }
  int bad_samples = 0;
  for (int i = 0; i < 3000; ++i) bad_samples += bad[i];
  EXPECT_EQ(wrong, 0) << summary.vecchia.BriefReport() << ", " << bad_samples << " bad";
  // Without the groups the offset clusters predict themselves and most of them stay.
  LeveragedGP ungrouped(Kernel::Matern(1.0, 0.01, 0.1, 2), options);
  ASSERT_TRUE(ungrouped.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  int found = 0, bad_count = 0;
  for (int i = 0; i < 3000; ++i) {
    bad_count += bad[i];
    found += bad[i] && ungrouped.leverage()[i] == 0.0;
  }
  EXPECT_LT(found, bad_count / 2);
}

// The group flags' chi-square quantiles (Wilson-Hilferty), against scipy.stats.chi2.isf at the
// two-sided normal tail of 3.89 (p = 1.0e-4): conservative by at most 7 %, exact in the limit.
TEST(ChiSquareTailQuantileTest, FollowsScipy) {
  const std::vector<std::pair<double, double>> expected = {
      {1, 15.1321}, {2, 18.4158}, {5, 25.7394}, {10, 35.5578}, {50, 95.9593}, {200, 283.0448}};
  for (const auto& [dof, quantile] : expected) {
    const double q = ChiSquareTailQuantile(dof, 3.89);
    EXPECT_GE(q, quantile * 0.999) << dof;
    EXPECT_LE(q, quantile * 1.08) << dof;
  }
}

}  // namespace
}  // namespace levgp

namespace levgp {
namespace {

// The paper's PLM on the nearest-neighbour likelihood (exact leverage gradient): at the clean
// field's kernel, the spiked samples' leverages fall and the clean ones' stay near 1.
TEST(LeveragedGpVecchiaPlmTest, ProximalLowersTheOutliersLeverages) {
  FieldOptions field;
  field.sensors = 1500;
  field.outlier_rate = 0.1;
  field.noise_sd = 0.05;
  field.seed = 4;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.likelihood.solver = SolverType::kVecchia;
  options.search.method = FitMethod::kProximal;
  // PLM's weight when this was written (its default until the one lambda of 24 December 2026):
  // at lambda 2 the spikes' mean leverage is 0.56.
  options.search.penalty.lambda = 1.0;
  options.hyperparameters.fit = false;
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.0144, 0.0025), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  ASSERT_EQ(summary.optimizer.size(), 1u);
  EXPECT_GT(summary.optimizer[0].iterations, 0);
  double outlier_mean = 0.0, clean_mean = 0.0;
  int outliers = 0;
  for (int i = 0; i < 1500; ++i) {
    if (p.is_outlier[i]) {
      outlier_mean += gp.leverage()[i];
      ++outliers;
    } else {
      clean_mean += gp.leverage()[i];
    }
  }
  outlier_mean /= outliers;
  clean_mean /= 1500 - outliers;
  EXPECT_LT(outlier_mean, 0.5);
  EXPECT_GT(clean_mean, 0.9);
}

}  // namespace
}  // namespace levgp
