#include "levgp/model/leveraged_gp.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <random>

#include "levgp/experiments/field.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace {

struct Data {
  Eigen::MatrixXd x, y;
};

Data Smooth1d(int n, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.05);
  Data d{Eigen::MatrixXd(n, 1), Eigen::MatrixXd(n, 1)};
  for (int i = 0; i < n; ++i) {
    d.x(i, 0) = u(engine);
    d.y(i, 0) = std::sin(2 * M_PI * d.x(i, 0)) + noise(engine);
  }
  return d;
}

LeveragedGP::Options Uncentred() {
  LeveragedGP::Options options;
  options.model.centre_outputs = false;
  return options;
}

// g = 0 decouples a sample from every g = 1 point, test points included: predictions are those of
// the data without it.
TEST(LeveragedGP, ASampleWithLeverageZeroDoesNotChangePredictions) {
  const Data d = Smooth1d(30, 1);
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.02, 0.01);
  Eigen::MatrixXd x_plus(31, 1), y_plus(31, 1);
  x_plus << d.x, 0.37;
  y_plus << d.y, 5.0;
  Eigen::VectorXd g = Eigen::VectorXd::Ones(31);
  g[30] = 0.0;
  for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
    LeveragedGP::Options options = Uncentred();
    options.model.modulation = modulation;
    LeveragedGP with(kernel, options), without(kernel, options);
    std::string error;
    ASSERT_TRUE(with.Condition(x_plus, y_plus, g, &error)) << error;
    ASSERT_TRUE(without.Condition(d.x, d.y, Eigen::VectorXd::Ones(30), &error)) << error;
    Eigen::MatrixXd test(5, 1);
    test << 0.1, 0.3, 0.37, 0.5, 0.9;
    Prediction a, b;
    ASSERT_TRUE(with.Predict(test, &a, &error));
    ASSERT_TRUE(without.Predict(test, &b, &error));
    EXPECT_LT((a.mean - b.mean).lpNorm<Eigen::Infinity>(), 1e-10);
    EXPECT_LT((a.variance - b.variance).lpNorm<Eigen::Infinity>(), 1e-10);
  }
}

// PredictMean is Predict without the variances: the same means bit for bit, across blocks of
// test points (600 > one block of 256), for both solvers; and it refuses an unfitted model.
TEST(LeveragedGP, PredictMeanEqualsPredictsMean) {
  const Data d = Smooth1d(80, 4);
  Eigen::MatrixXd test(600, 1);
  for (int i = 0; i < 600; ++i) test(i, 0) = i / 599.0;
  Eigen::VectorXd g = Eigen::VectorXd::Ones(80);
  g[3] = 0.0;
  g[40] = 0.5;
  for (const Kernel& kernel :
       {Kernel::SquaredExponential(1.0, 0.02, 0.01), Kernel::Wendland(1.0, 0.3, 0.01)}) {
    LeveragedGP gp(kernel, LeveragedGP::Options());
    std::string error;
    Eigen::MatrixXd mean;
    EXPECT_FALSE(gp.PredictMean(test, &mean, &error));
    ASSERT_TRUE(gp.Condition(d.x, d.y, g, &error)) << error;
    Prediction full;
    ASSERT_TRUE(gp.Predict(test, &full, &error)) << error;
    ASSERT_TRUE(gp.PredictMean(test, &mean, &error)) << error;
    EXPECT_TRUE(mean == full.mean);
  }
}

// The paper's Fig. 1: a negative example (g = -1) pushes the fit away from its output.
TEST(LeveragedGP, ANegativeExamplePushesTheFitAway) {
  const Data d = Smooth1d(20, 2);
  Eigen::MatrixXd x(21, 1), y(21, 1);
  x << d.x, 0.5;
  y << d.y, 0.8;
  Eigen::VectorXd g = Eigen::VectorXd::Ones(21);
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.01, 0.01);
  LeveragedGP positive(kernel, Uncentred()), negative(kernel, Uncentred());
  std::string error;
  ASSERT_TRUE(positive.Condition(x, y, g, &error));
  g[20] = -1.0;
  ASSERT_TRUE(negative.Condition(x, y, g, &error));
  Eigen::MatrixXd at(1, 1);
  at << 0.5;
  Prediction p, q;
  ASSERT_TRUE(positive.Predict(at, &p, &error));
  ASSERT_TRUE(negative.Predict(at, &q, &error));
  EXPECT_GT(std::abs(q.mean(0, 0) - 0.8), std::abs(p.mean(0, 0) - 0.8) + 0.5);
}

TEST(LeveragedGP, ConditionRejectsLeveragesOutsideMinusOneToOne) {
  const Data d = Smooth1d(5, 3);
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.1, 0.01));
  std::string error;
  EXPECT_FALSE(gp.Condition(d.x, d.y, Eigen::VectorXd::Constant(5, 1.5), &error));
  EXPECT_NE(error.find("[-1, 1]"), std::string::npos);
}

// Issue 2: a planted outlier among inliers gets leverage < 0.5 under l1-PLM while at least 90% of
// the inliers stay above 0.9.
TEST(LeveragedGP, ProximalL1FlagsAPlantedOutlierAndKeepsTheInliers) {
  Data d = Smooth1d(60, 4);
  const int planted = 17;
  d.y(planted, 0) += 3.0;
  LeveragedGP::Options options;
  options.search.method = FitMethod::kProximal;
  options.search.penalty.regularizer = Regularizer::kL1;
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.02, 0.0025), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(d.x, d.y, &summary)) << summary.message;
  EXPECT_LT(gp.leverage()[planted], 0.5) << summary.FullReport();
  int high = 0;
  for (int i = 0; i < 60; ++i)
    if (i != planted) high += gp.leverage()[i] > 0.9;
  EXPECT_GE(high, 0.9 * 59) << summary.FullReport();
}

TEST(LeveragedGP, DefaultFitFlagsPlantedOutliersWithFittedHyperparameters) {
  Data d = Smooth1d(80, 5);
  for (int k : {5, 25, 60}) d.y(k, 0) -= 2.0;
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  LeveragedGP gp(InitialKernel(KernelType::kSquaredExponential, d.x, d.y), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(d.x, d.y, &summary)) << summary.message;
  for (int k : {5, 25, 60}) EXPECT_LT(gp.leverage()[k], 0.5) << summary.FullReport();
  EXPECT_LE(SparsityLevel(gp.leverage()), 6.0 / 80);
}

// FitMethod::kNone is the plain GP: every leverage 1 where the default flags the planted outliers,
// and its kernel is the plain GP's maximum likelihood on all samples (HyperparameterFit at g = 1
// from the same start), bit for bit.
TEST(LeveragedGP, MethodNoneIsThePlainGpWithItsOwnHyperparameterFit) {
  Data d = Smooth1d(80, 5);
  for (int k : {5, 25, 60}) d.y(k, 0) -= 2.0;
  const Kernel start = InitialKernel(KernelType::kSquaredExponential, d.x, d.y);
  LeveragedGP::Options options = Uncentred();
  options.hyperparameters.fit = true;
  options.search.method = FitMethod::kNone;
  LeveragedGP gp(start, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(d.x, d.y, &summary)) << summary.message;
  EXPECT_TRUE((gp.leverage().array() == 1.0).all());
  EXPECT_TRUE(summary.binary.empty() && summary.optimizer.empty() && summary.robust.steps == 0);

  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(80);
  MarginalLikelihood likelihood(d.x, d.y, start, options.model.modulation, options.likelihood);
  Kernel plain = start;
  HyperparameterFit::Summary hyper;
  ASSERT_TRUE(HyperparameterFit(options.hyperparameters.fit_options)
                  .Fit(&likelihood, ones, &plain, &hyper));
  EXPECT_EQ(gp.kernel().LogHyperparameters(), plain.LogHyperparameters());
  EXPECT_DOUBLE_EQ(summary.final_log_marginal_likelihood, hyper.final_log_marginal_likelihood);

  FitMethod parsed;
  ASSERT_TRUE(FromString("none", &parsed));
  EXPECT_EQ(parsed, FitMethod::kNone);
  EXPECT_STREQ(ToString(FitMethod::kNone), "none");
}

// The joint predictive covariance: symmetric, positive semi-definite, its diagonal Predict's
// variance; test inputs of the wrong width refused.
TEST(LeveragedGP, PredictCovarianceHasPredictsVarianceOnItsDiagonal) {
  Data d = Smooth1d(40, 3);
  d.y(7, 0) += 3.0;
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.02, 0.01));
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(d.x, d.y, &summary)) << summary.message;
  ASSERT_LT(gp.leverage()[7], 0.5);  // a flagged sample makes the modulation count
  Eigen::MatrixXd test(9, 1);
  for (int i = 0; i < 9; ++i) test(i, 0) = -0.1 + 0.15 * i;
  Prediction prediction;
  Eigen::MatrixXd covariance;
  std::string error;
  ASSERT_TRUE(gp.Predict(test, &prediction, &error)) << error;
  ASSERT_TRUE(gp.PredictCovariance(test, &covariance, &error)) << error;
  ASSERT_EQ(covariance.rows(), 9);
  EXPECT_EQ(covariance, covariance.transpose());
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(covariance(i, i), prediction.variance(i, 0), 1e-12) << i;
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(covariance).eigenvalues().minCoeff(),
            -1e-12);
  EXPECT_FALSE(gp.PredictCovariance(Eigen::MatrixXd(2, 2), &covariance, &error));
  EXPECT_NE(error.find("columns"), std::string::npos) << error;
}

// The default fit on a field with 20% outliers at least halves the plain GP's reconstruction error
// (the target; the full measurement is in docs/robust_fit.md).
TEST(LeveragedGP, DefaultFitHalvesThePlainGpErrorOnAFieldWithOutliers) {
  FieldOptions field;
  field.outlier_rate = 0.2;
  field.seed = 11;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  LeveragedGP robust(InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(robust.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  // The plain GP gets its own maximum-likelihood hyperparameters, on the same centred outputs.
  const Eigen::MatrixXd centred = p.outputs.rowwise() - robust.output_offset();
  Kernel plain_kernel = InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs);
  MarginalLikelihood plain_likelihood(p.inputs, centred, plain_kernel, Modulation::kSmooth);
  HyperparameterFit::Summary hyper_summary;
  ASSERT_TRUE(HyperparameterFit().Fit(&plain_likelihood, Eigen::VectorXd::Ones(200), &plain_kernel,
                                      &hyper_summary));
  LeveragedGP plain(plain_kernel);
  std::string condition_error;
  ASSERT_TRUE(plain.Condition(p.inputs, p.outputs, Eigen::VectorXd::Ones(200), &condition_error));
  Prediction a, b;
  std::string error;
  ASSERT_TRUE(plain.Predict(p.grid_inputs, &a, &error));
  ASSERT_TRUE(robust.Predict(p.grid_inputs, &b, &error));
  const double plain_rmse = Rmse(a.mean.col(0), p.grid_truth);
  const double robust_rmse = Rmse(b.mean.col(0), p.grid_truth);
  EXPECT_LT(robust_rmse, 0.5 * plain_rmse);
  double recall, precision;
  DetectionScores(robust.leverage(), p.is_outlier, 0.5, &recall, &precision);
  EXPECT_GT(recall, 0.5);
  EXPECT_GT(precision, 0.8);
}

// Above hyperparameter_subsample the hyperparameters are fitted on a subsample, with the radius
// capped by the neighbours it has among all samples; the leverages still see every sample.
// Above the subsample on the sparse path the robust start's steps run on every sample by the
// nearest-neighbour likelihood (RobustStart::Options::on_every_sample): the data of the test below,
// whose subsampled steps found recall 0.32 at precision 0.93 with w2 = 0.0039 (truth 0.01).
TEST(LeveragedGP, TheSparseRobustStartRunsOnEverySampleAboveTheSubsample) {
  FieldOptions field;
  field.sensors = 600;
  field.outlier_rate = 0.2;
  field.seed = 12;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.hyperparameters.subsample = 200;
  options.hyperparameters.fit_options.max_mean_neighbours = 40.0;
  options.likelihood.solver = SolverType::kCholmod;
  const Kernel start = InitialKernel(KernelType::kWendland, p.inputs, p.outputs);
  LeveragedGP robust(start, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(robust.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  EXPECT_TRUE(summary.robust.on_every_sample);
  EXPECT_EQ(summary.robust.samples, 600);
  EXPECT_EQ(summary.robust.flagged, summary.robust.vecchia.flagged);
  EXPECT_EQ(summary.robust.scores.size(), 600);
  // The sparse path's radius cap holds for the kernel the steps hand back.
  EXPECT_LE(robust.kernel().support_radius(),
            RadiusForNeighbours(p.inputs, start, 40.0) * (1 + 1e-9));
  double recall, precision;
  DetectionScores(robust.leverage(), p.is_outlier, 0.5, &recall, &precision);
  // Measured: recall 0.41, precision 0.875, w2 = 0.0116 at the normal flag threshold 3.89; 0.358
  // at the clean-tail threshold 4.81 (outliers that read another field are partly
  // indistinguishable from it). The subsample's w2 = 0.0039 would fail here.
  EXPECT_GT(recall, 0.32);
  EXPECT_GT(precision, 0.8);
  EXPECT_GT(robust.kernel().noise_variance(), 0.01 / 1.5);
  EXPECT_LT(robust.kernel().noise_variance(), 0.01 * 1.5);
}

TEST(LeveragedGP, FitsHyperparametersOnASubsampleAboveItsSize) {
  FieldOptions field;
  field.sensors = 600;
  field.outlier_rate = 0.2;
  field.seed = 12;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.hyperparameters.subsample = 200;
  options.robust_start.on_every_sample =
      false;  // the subsampled steps (the default runs on every sample)
  options.search.flip.max_ball_samples =
      0;  // ball inversion on the sparse path is slow; not under test
  options.hyperparameters.fit_options.max_mean_neighbours =
      40.0;  // a cheap support for a unit test
  options.likelihood.solver = SolverType::kCholmod;
  const Kernel start = InitialKernel(KernelType::kWendland, p.inputs, p.outputs);
  LeveragedGP robust(start, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(robust.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  // The robust start's concentration steps ran on the subsample (its fits are its own).
  EXPECT_EQ(summary.robust.samples, 200) << summary.FullReport();
  EXPECT_FALSE(summary.robust.fits.empty());
  const double cap = RadiusForNeighbours(p.inputs, start, 40.0);
  EXPECT_LE(robust.kernel().support_radius(), cap * (1 + 1e-9));
  EXPECT_EQ(robust.leverage().size(), 600);
  double recall, precision;
  DetectionScores(robust.leverage(), p.is_outlier, 0.5, &recall, &precision);
  // Outliers that read another field, with a 40-neighbour support. A random 200 of the 600 keeps
  // 13 neighbours per point, too few for the noise (DensityPreservingSubsample): it gave w2 =
  // 0.084 (8.4 times the truth), recall 0.44 and precision 0.85; the window of the nearest 200
  // gives w2 = 0.0039, recall 0.32 and precision 0.93 (measured). The final kernel is then
  // refitted on the unflagged samples, of which 14 % still read another field: w2 = 0.052, the
  // noise those samples make (measured; 0.106 at the clean-tail flag threshold 4.81, which leaves
  // more of them unflagged); the collapse of the thinned subsample would be far below.
  EXPECT_GT(recall, 0.25);
  EXPECT_GT(precision, 0.85);
  EXPECT_GT(robust.kernel().noise_variance(), 0.01 / 3.0);
  EXPECT_LT(robust.kernel().noise_variance(), 0.01 * 20.0);
  // The plain start and its refits take the same subsample.
  options.hyperparameters.robust_start = false;
  LeveragedGP plain(start, options);
  ASSERT_TRUE(plain.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  ASSERT_FALSE(summary.hyperparameters.empty());
  for (const HyperparameterFit::Summary& h : summary.hyperparameters)
    EXPECT_NE(h.message.find("subsample of 200 of 600"), std::string::npos) << h.message;
}

TEST(LeveragedGP, WorksWithOneSampleAndWithDuplicateInputs) {
  Eigen::MatrixXd x(1, 2), y(1, 1);
  x << 0.3, 0.4;
  y << 2.0;
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  LeveragedGP one(InitialKernel(KernelType::kSquaredExponential, x, y), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(one.Fit(x, y, &summary)) << summary.message;
  Prediction p;
  std::string error;
  ASSERT_TRUE(one.Predict(x, &p, &error));
  EXPECT_TRUE(p.mean.allFinite());
  EXPECT_NEAR(p.mean(0, 0), 2.0, 1e-9);  // the median offset of one sample is the sample

  Eigen::MatrixXd xd(6, 1), yd(6, 1);
  xd << 0.1, 0.1, 0.1, 0.5, 0.5, 0.9;
  yd << 1.0, 1.1, 0.9, 0.0, 0.1, -1.0;
  LeveragedGP dup(InitialKernel(KernelType::kSquaredExponential, xd, yd), options);
  ASSERT_TRUE(dup.Fit(xd, yd, &summary)) << summary.message;
  ASSERT_TRUE(dup.Predict(xd, &p, &error));
  EXPECT_TRUE(p.mean.allFinite());
  EXPECT_TRUE(p.variance.allFinite());
}

TEST(LeveragedGP, MultipleOutputsShareOneLeverage) {
  Data d = Smooth1d(50, 6);
  Eigen::MatrixXd y(50, 2);
  y.col(0) = d.y.col(0);
  y.col(1) = -2.0 * d.y.col(0);
  y(7, 0) += 3.0;
  y(7, 1) -= 6.0;
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.02, 0.0025));
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(d.x, y, &summary)) << summary.message;
  EXPECT_EQ(gp.leverage().size(), 50);
  EXPECT_LT(gp.leverage()[7], 0.5);
  Prediction p;
  std::string error;
  ASSERT_TRUE(gp.Predict(d.x, &p, &error));
  EXPECT_EQ(p.mean.cols(), 2);
}

TEST(LeveragedGP, DefaultOptionsAreValid) {
  std::string error;
  EXPECT_TRUE(LeveragedGP::Options().IsValid(&error)) << error;
}

}  // namespace
}  // namespace levgp

namespace levgp {
namespace {

// Tied demonstrations with fitted hyperparameters (the default fit): 6 demonstrations of one shape
// and 2 of another, each demonstration one group. The good ones end at exactly 1, the foreign ones
// at 0, and the prediction is within 1.1x of a GP fitted on the good demonstrations alone.
TEST(LeveragedGP, TiedDemonstrationsEndAtZeroOrOne) {
  std::mt19937 engine(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.05);
  const int per_demo = 20, demos = 8;
  Eigen::MatrixXd x(per_demo * demos, 1), y(per_demo * demos, 1);
  std::vector<int> groups(per_demo * demos);
  for (int demo = 0; demo < demos; ++demo) {
    for (int k = 0; k < per_demo; ++k) {
      const int i = demo * per_demo + k;
      x(i, 0) = u(engine);
      const double t = 2 * M_PI * x(i, 0);
      y(i, 0) = (demo < 6 ? std::sin(t) : 0.8 * std::cos(t) + 0.3) + noise(engine);
      groups[i] = demo;
    }
  }
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.likelihood.threads = 1;
  LeveragedGP gp(InitialKernel(KernelType::kSquaredExponential, x, y), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(x, y, &summary, Eigen::VectorXd(), groups)) << summary.message;
  for (int i = 0; i < x.rows(); ++i) {
    EXPECT_EQ(gp.leverage()[i], i < 6 * per_demo ? 1.0 : 0.0) << "sample " << i << "\n"
                                                              << summary.FullReport();
  }
  // The reference: maximum likelihood on the good demonstrations only.
  const Eigen::MatrixXd good_x = x.topRows(6 * per_demo), good_y = y.topRows(6 * per_demo);
  LeveragedGP::Options plain;
  plain.hyperparameters.fit = true;
  plain.hyperparameters.robust_start = false;
  plain.search.penalty.lambda = 1e9;  // nothing flagged
  plain.likelihood.threads = 1;
  LeveragedGP reference(InitialKernel(KernelType::kSquaredExponential, good_x, good_y), plain);
  LeveragedGP::Summary reference_summary;
  ASSERT_TRUE(reference.Fit(good_x, good_y, &reference_summary)) << reference_summary.message;
  Eigen::MatrixXd grid(101, 1);
  Eigen::VectorXd truth(101);
  for (int k = 0; k <= 100; ++k) {
    grid(k, 0) = k / 100.0;
    truth[k] = std::sin(2 * M_PI * grid(k, 0));
  }
  Prediction ours, theirs;
  ASSERT_TRUE(gp.Predict(grid, &ours, nullptr));
  ASSERT_TRUE(reference.Predict(grid, &theirs, nullptr));
  EXPECT_LE(Rmse(ours.mean.col(0), truth), 1.1 * Rmse(theirs.mean.col(0), truth));
}

}  // namespace
}  // namespace levgp

namespace levgp {
namespace {

// The full-scale model takes the dense path's kernel (both fit it by the exact GP on the same
// subsample), flags nearly the same samples and predicts nearly as well; the flip search, which
// reads B beyond the pattern as zero, is refused on it.
TEST(LeveragedGP, FullScaleFitFollowsTheDenseFit) {
  FieldOptions field;
  field.sensors = 700;
  field.outlier_rate = 0.1;
  field.seed = 21;
  const FieldProblem p = MakeFieldProblem(field);
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.hyperparameters.subsample = 300;
  // The steps' kernel, which both fit alike; the final refit would follow each model's own flags.
  options.robust_start.final_refit = false;
  const Kernel start = InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs);
  LeveragedGP dense(start, options);
  LeveragedGP::Summary dense_summary;
  ASSERT_TRUE(dense.Fit(p.inputs, p.outputs, &dense_summary)) << dense_summary.message;
  EXPECT_EQ(dense_summary.solver, "dense");
  options.likelihood.solver = SolverType::kFullScale;
  options.likelihood.full_scale.inducing_points = 150;
  options.likelihood.full_scale.taper_neighbours = 40;
  LeveragedGP full_scale(start, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(full_scale.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  EXPECT_EQ(summary.solver, "full-scale");
  EXPECT_EQ(full_scale.kernel().LogHyperparameters(), dense.kernel().LogHyperparameters());
  int agree = 0;
  for (int i = 0; i < 700; ++i)
    agree += (full_scale.leverage()[i] < 0.5) == (dense.leverage()[i] < 0.5);
  EXPECT_GE(agree, 0.97 * 700);
  double recall, precision;
  DetectionScores(full_scale.leverage(), p.is_outlier, 0.5, &recall, &precision);
  EXPECT_GT(recall, 0.5);
  EXPECT_GT(precision, 0.8);
  Prediction a, b;
  std::string error;
  ASSERT_TRUE(dense.Predict(p.grid_inputs, &a, &error)) << error;
  ASSERT_TRUE(full_scale.Predict(p.grid_inputs, &b, &error)) << error;
  EXPECT_LT(Rmse(b.mean.col(0), p.grid_truth), 1.3 * Rmse(a.mean.col(0), p.grid_truth));
  // The approximation may only lose information: its variance is not far below the exact one.
  EXPECT_GT(b.variance.mean(), 0.8 * a.variance.mean());
  Eigen::MatrixXd mean_only;
  ASSERT_TRUE(full_scale.PredictMean(p.grid_inputs, &mean_only, &error)) << error;
  EXPECT_EQ(mean_only, b.mean);

  // A fit that would need the flip search is refused before the robust start, which takes minutes
  // at the sizes that are full-scale (it used to run first and then fail).
  LeveragedGP::Options searching_options = options;
  searching_options.search.refine_robust_start = true;
  LeveragedGP searching(start, searching_options);
  EXPECT_FALSE(searching.Fit(p.inputs, p.outputs, &summary));
  EXPECT_NE(summary.message.find("full-scale"), std::string::npos) << summary.message;
  EXPECT_EQ(summary.robust.steps, 0);
  EXPECT_TRUE(summary.hyperparameters.empty());
  // Tied leverages need no flip search there: the robust start trims whole groups.
  std::vector<int> groups(p.inputs.rows());
  for (size_t i = 0; i < groups.size(); ++i) groups[i] = static_cast<int>(i / 4);
  LeveragedGP grouped(start, options);
  ASSERT_TRUE(grouped.Fit(p.inputs, p.outputs, &summary, Eigen::VectorXd(), groups))
      << summary.message;
  EXPECT_GT(summary.robust.steps, 0);
  int flagged = 0;
  for (Eigen::Index i = 0; i < p.inputs.rows(); ++i) {
    EXPECT_EQ(grouped.leverage()[i], grouped.leverage()[i - i % 4]) << "sample " << i;
    flagged += grouped.leverage()[i] < 0.5;
  }
  EXPECT_GT(flagged, 0);
}

}  // namespace
}  // namespace levgp
