// The facade on the nearest-neighbour model (LikelihoodOptions::solver kVecchia).
#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "levgp/experiments/field.h"
#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"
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
  options.fit_hyperparameters = true;
  LeveragedGP gp(Kernel::Matern(1.0, 0.01, 0.1, 1), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  EXPECT_EQ(summary.solver, "vecchia");
  EXPECT_FALSE(summary.vecchia.rounds.empty());
  double recall = 0.0, precision = 0.0;
  DetectionScores(gp.leverage(), p.is_outlier, 0.5, &recall, &precision);
  EXPECT_GT(recall, 0.8);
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

TEST_F(LeveragedGpVecchiaTest, RefusesGroups) {
  FieldOptions field;
  field.sensors = 100;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.likelihood.solver = SolverType::kVecchia;
  options.groups.assign(100, 0);
  LeveragedGP gp(Kernel::Matern(1.0, 0.01, 0.1, 1), options);
  LeveragedGP::Summary summary;
  EXPECT_FALSE(gp.Fit(p.inputs, p.outputs, &summary));
  EXPECT_NE(summary.message.find("groups"), std::string::npos) << summary.message;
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
  options.method = FitMethod::kProximal;
  options.fit_hyperparameters = false;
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
