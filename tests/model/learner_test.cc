// Tests of the experiments' methods (src/model/learner.cc, src/model/baselines/).
#include "levgp/model/learner.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/dense_cholesky.h"
#include "model/baselines.h"
#include "model/baselines/common.h"

namespace levgp {
namespace {

// Squared exponential by its formula, independent of the library's kernel code.
Eigen::MatrixXd SeCovariance(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, double g2,
                             double l2) {
  Eigen::MatrixXd k(a.rows(), b.rows());
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    for (Eigen::Index j = 0; j < b.rows(); ++j)
      k(i, j) = g2 * std::exp(-0.5 * (a.row(i) - b.row(j)).squaredNorm() / l2);
  return k;
}

// A smooth 1-D signal with noise sd 0.1 and `num_outliers` samples shifted by +1.0 (10 sd).
struct OutlierData {
  Eigen::MatrixXd x, y, y_clean_function;
  std::vector<int> outliers;
};

OutlierData MakeOutlierData(int n, int num_outliers, std::uint64_t seed) {
  std::mt19937_64 engine(seed);
  std::uniform_real_distribution<double> uniform(0.0, 10.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  OutlierData data;
  data.x.resize(n, 1);
  data.y.resize(n, 1);
  data.y_clean_function.resize(n, 1);
  for (int i = 0; i < n; ++i) {
    data.x(i, 0) = uniform(engine);
    data.y_clean_function(i, 0) = std::sin(data.x(i, 0));
    data.y(i, 0) = data.y_clean_function(i, 0) + normal(engine);
  }
  for (int k = 0; k < num_outliers; ++k) {
    const int i = (k * n) / num_outliers + 3;
    data.outliers.push_back(i);
    data.y(i, 0) += 1.0;
  }
  return data;
}

Eigen::MatrixXd Grid(double lo, double hi, int count) {
  Eigen::MatrixXd g(count, 1);
  for (int i = 0; i < count; ++i) g(i, 0) = lo + (hi - lo) * i / (count - 1);
  return g;
}

Eigen::MatrixXd Rows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(rows.size(), m.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(r) = m.row(rows[r]);
  return out;
}

std::vector<int> Complement(int n, const std::vector<int>& removed) {
  std::vector<int> kept;
  for (int i = 0; i < n; ++i)
    if (std::find(removed.begin(), removed.end(), i) == removed.end()) kept.push_back(i);
  return kept;
}

TEST(LearnerTest, EveryNameIsConstructibleAndUnknownNamesAreRefused) {
  const std::vector<std::string> names = LearnerNames();
  EXPECT_EQ(names.size(), 10u);
  for (const std::string& name : names) {
    std::string error;
    const std::unique_ptr<Learner> learner = MakeLearner(name, LearnerOptions(), &error);
    ASSERT_NE(learner, nullptr) << name << ": " << error;
    EXPECT_EQ(learner->name(), name);
  }
  std::string error;
  EXPECT_EQ(MakeLearner("LfD-Nope", LearnerOptions(), &error), nullptr);
  EXPECT_NE(error.find("unknown learner 'LfD-Nope'"), std::string::npos) << error;
}

TEST(LearnerTest, UnfittedLearnersRefuseToPredict) {
  for (const std::string& name : LearnerNames()) {
    std::string error;
    const auto learner = MakeLearner(name, LearnerOptions(), &error);
    Eigen::MatrixXd mean;
    EXPECT_FALSE(learner->Predict(Eigen::MatrixXd::Zero(2, 1), &mean, &error)) << name;
    EXPECT_FALSE(error.empty()) << name;
  }
}

TEST(LearnerTest, PlainGpEqualsTheHandComputedPosteriorMean) {
  Eigen::MatrixXd x(3, 1), y(3, 1), test(2, 1);
  x << 0.0, 0.5, 1.3;
  y << 1.0, 2.0, 0.5;
  test << 0.2, 0.9;
  const double g2 = 1.5, l2 = 0.4, w2 = 0.1;
  LearnerOptions options;
  options.fit_hyperparameters = false;
  options.hyperparameters = Kernel::SquaredExponential(g2, l2, w2);
  std::string error;
  auto gp = MakeLearner("LfD-GP", options, &error);
  ASSERT_TRUE(gp->Fit(x, y, {}, &error)) << error;
  Eigen::MatrixXd mean;
  ASSERT_TRUE(gp->Predict(test, &mean, &error)) << error;
  // Zero-mean GP on outputs centred at their median (1.0).
  Eigen::MatrixXd K = SeCovariance(x, x, g2, l2);
  K.diagonal().array() += w2;
  const Eigen::VectorXd alpha = K.llt().solve((y.array() - 1.0).matrix());
  const Eigen::VectorXd expected = (SeCovariance(test, x, g2, l2) * alpha).array() + 1.0;
  EXPECT_NEAR(mean(0, 0), expected[0], 1e-10);
  EXPECT_NEAR(mean(1, 0), expected[1], 1e-10);
  EXPECT_EQ(gp->leverage(), Eigen::VectorXd::Ones(3));
}

TEST(LearnerTest, KnnCrossValidationPicksTheHandComputedK) {
  // Gaps 1, 2, 4, 8: no ties between neighbour distances.
  Eigen::MatrixXd x(5, 1), y(5, 1);
  x << 0.0, 1.0, 3.0, 7.0, 15.0;
  y << 1.0, 3.0, 2.0, 2.0, 6.0;
  // Leave-one-out sums of squared errors by hand: k = 1: 4+4+1+0+16 = 25; k = 2: 6.25+2.25+0+
  // 0.25+12 = 20.75; k = 3: 16/9+16/9+0+0+121/9 = 17; k = 4: 23.125. So k = 3.
  LearnerOptions options;
  options.knn_max_k = 20;  // clipped to n - 1 = 4
  std::string error;
  auto knn = MakeLearner("LfD-kNN", options, &error);
  ASSERT_TRUE(knn->Fit(x, y, {}, &error)) << error;
  Eigen::MatrixXd test(2, 1), mean;
  test << 2.2, 12.0;
  ASSERT_TRUE(knn->Predict(test, &mean, &error)) << error;
  // 2.2: nearest 3, 1, 0 -> (2 + 3 + 1) / 3; 12: nearest 15, 7, 3 -> (6 + 2 + 2) / 3.
  EXPECT_NEAR(mean(0, 0), 2.0, 1e-12);
  EXPECT_NEAR(mean(1, 0), 10.0 / 3.0, 1e-12);
  // With k at most 2 the smaller error of 25 and 20.75 picks k = 2: the means of two neighbours.
  options.knn_max_k = 2;
  knn = MakeLearner("LfD-kNN", options, &error);
  ASSERT_TRUE(knn->Fit(x, y, {}, &error)) << error;
  ASSERT_TRUE(knn->Predict(test, &mean, &error)) << error;
  EXPECT_NEAR(mean(0, 0), 2.5, 1e-12);
  EXPECT_NEAR(mean(1, 0), 4.0, 1e-12);
  // A tie: outputs 0, 0, 0, 0, 1 give LOO errors 1 (k = 1) and 1 (k = 2, the last sample's two
  // neighbours are both 0); the smaller k wins, so 12 predicts its single nearest output, 1.
  Eigen::MatrixXd tie = Eigen::MatrixXd::Zero(5, 1);
  tie(4, 0) = 1.0;
  ASSERT_TRUE(knn->Fit(x, tie, {}, &error)) << error;
  ASSERT_TRUE(knn->Predict(test, &mean, &error)) << error;
  EXPECT_DOUBLE_EQ(mean(1, 0), 1.0);
}

// The clean-data GP (LfD-Ref) and a robust learner, on 5 of 100 samples shifted by 10 sd.
void ExpectFlagsOutliersAndMatchesCleanGp(const std::string& name) {
  const OutlierData data = MakeOutlierData(100, 5, 7);
  std::string error;
  auto learner = MakeLearner(name, LearnerOptions(), &error);
  ASSERT_TRUE(learner->Fit(data.x, data.y, {}, &error)) << name << ": " << error;
  const Eigen::VectorXd g = learner->leverage();
  ASSERT_EQ(g.size(), 100);
  for (int i : data.outliers) EXPECT_EQ(g[i], 0.0) << name << " missed outlier " << i;
  int false_positives = 0;
  for (int i : Complement(100, data.outliers)) false_positives += g[i] == 0.0;
  EXPECT_LE(false_positives, 2) << name;

  auto reference = MakeLearner("LfD-Ref", LearnerOptions(), &error);
  const std::vector<int> clean = Complement(100, data.outliers);
  ASSERT_TRUE(reference->Fit(Rows(data.x, clean), Rows(data.y, clean), {}, &error)) << error;
  auto plain = MakeLearner("LfD-GP", LearnerOptions(), &error);
  ASSERT_TRUE(plain->Fit(data.x, data.y, {}, &error)) << error;
  const Eigen::MatrixXd grid = Grid(0.5, 9.5, 91);
  Eigen::MatrixXd robust_mean, reference_mean, plain_mean;
  ASSERT_TRUE(learner->Predict(grid, &robust_mean, &error)) << error;
  ASSERT_TRUE(reference->Predict(grid, &reference_mean, &error)) << error;
  ASSERT_TRUE(plain->Predict(grid, &plain_mean, &error)) << error;
  const double robust_gap = (robust_mean - reference_mean).cwiseAbs().maxCoeff();
  const double plain_gap = (plain_mean - reference_mean).cwiseAbs().maxCoeff();
  EXPECT_LT(robust_gap, 0.05) << name;
  EXPECT_LT(robust_gap, 0.5 * plain_gap) << name << " plain GP gap " << plain_gap;
}

TEST(LearnerTest, TrimmingFlagsGrossOutliersAndMatchesTheCleanGp) {
  ExpectFlagsOutliersAndMatchesCleanGp("LfD-Trim");
}

TEST(LearnerTest, RelevancePursuitFlagsGrossOutliersAndMatchesTheCleanGp) {
  ExpectFlagsOutliersAndMatchesCleanGp("RRP");
}

// log N(Y; 0, K) summed over the columns of Y.
double LogMarginal(const Eigen::MatrixXd& K, const Eigen::MatrixXd& Y) {
  const Eigen::LLT<Eigen::MatrixXd> llt(K);
  const Eigen::MatrixXd L = llt.matrixL();
  const double log_det = 2.0 * L.diagonal().array().log().sum();
  return -0.5 * Y.cwiseProduct(llt.solve(Y)).sum() - 0.5 * Y.cols() * log_det -
         0.5 * Y.size() * std::log(2.0 * M_PI);
}

// Golden-section search for the maximiser of the LML over log rho_i in [log lo, log hi].
double NumericalBestRho(Eigen::MatrixXd K, const Eigen::MatrixXd& Y, int i, double current) {
  auto value = [&](double log_rho) {
    Eigen::MatrixXd k = K;
    k(i, i) += std::exp(log_rho) - current;
    return LogMarginal(k, Y);
  };
  double a = std::log(1e-8), b = std::log(1e3);
  const double ratio = 0.5 * (std::sqrt(5.0) - 1.0);
  double c = b - ratio * (b - a), d = a + ratio * (b - a);
  for (int it = 0; it < 200; ++it) {
    if (value(c) > value(d)) {
      b = d;
    } else {
      a = c;
    }
    c = b - ratio * (b - a);
    d = a + ratio * (b - a);
  }
  return std::exp(0.5 * (a + b));
}

TEST(LearnerTest, RelevancePursuitClosedFormMatchesNumericalMaximisation) {
  // Two outputs sharing one rho per sample; sample 4 already carries rho = 0.3, sample 6 is an
  // outlier in both outputs.
  const int n = 12;
  Eigen::MatrixXd x(n, 1), Y(n, 2);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = 0.37 * i;
    Y(i, 0) = std::sin(x(i, 0)) + 0.05 * std::cos(7.0 * i);
    Y(i, 1) = std::cos(x(i, 0)) + 0.05 * std::sin(5.0 * i);
  }
  Y(6, 0) += 2.0;
  Y(6, 1) -= 1.5;
  Eigen::MatrixXd K = SeCovariance(x, x, 1.0, 0.5);
  K.diagonal().array() += 0.01;
  K(4, 4) += 0.3;
  for (int i : {6, 4}) {
    const double current = i == 4 ? 0.3 : 0.0;
    Eigen::MatrixXd k = K;
    const Eigen::MatrixXd inverse = k.llt().solve(Eigen::MatrixXd::Identity(n, n));
    const internal::ExtraNoiseOptimum optimum =
        internal::OptimalExtraNoise(inverse, inverse * Y, i, current);
    const double numerical = NumericalBestRho(K, Y, i, current);
    ASSERT_GT(optimum.rho, 0.01) << i;
    EXPECT_NEAR(optimum.rho, numerical, 1e-5 * numerical) << i;
    // The reported gain is the exact change of the LML.
    Eigen::MatrixXd moved = K;
    moved(i, i) += optimum.rho - current;
    EXPECT_NEAR(optimum.gain, LogMarginal(moved, Y) - LogMarginal(K, Y), 1e-8) << i;
  }
  // An inlier of clean smooth data: no extra noise, no gain, and the LML falls as rho grows.
  Eigen::MatrixXd clean(n, 2);
  for (int i = 0; i < n; ++i) clean.row(i) << std::sin(x(i, 0)), std::cos(x(i, 0));
  Eigen::MatrixXd K_clean = SeCovariance(x, x, 1.0, 0.5);
  K_clean.diagonal().array() += 0.01;
  const Eigen::MatrixXd inverse = K_clean.llt().solve(Eigen::MatrixXd::Identity(n, n));
  const internal::ExtraNoiseOptimum inlier =
      internal::OptimalExtraNoise(inverse, inverse * clean, 5, 0.0);
  EXPECT_EQ(inlier.rho, 0.0);
  EXPECT_EQ(inlier.gain, 0.0);
  Eigen::MatrixXd bumped = K_clean;
  bumped(5, 5) += 1e-3;
  EXPECT_LT(LogMarginal(bumped, clean), LogMarginal(K_clean, clean));
}

TEST(LearnerTest, StudentTGpResistsAGrossOutlier) {
  OutlierData data = MakeOutlierData(80, 0, 11);
  const int planted = 40;
  data.y(planted, 0) += 3.0;  // 30 sd
  std::string error;
  auto robust = MakeLearner("LfD-RGP", LearnerOptions(), &error);
  auto plain = MakeLearner("LfD-GP", LearnerOptions(), &error);
  ASSERT_TRUE(robust->Fit(data.x, data.y, {}, &error)) << error;
  ASSERT_TRUE(plain->Fit(data.x, data.y, {}, &error)) << error;
  Eigen::MatrixXd at_outlier = data.x.row(planted);
  Eigen::MatrixXd robust_mean, plain_mean;
  ASSERT_TRUE(robust->Predict(at_outlier, &robust_mean, &error)) << error;
  ASSERT_TRUE(plain->Predict(at_outlier, &plain_mean, &error)) << error;
  const double truth = data.y_clean_function(planted, 0);
  const double robust_error = std::abs(robust_mean(0, 0) - truth);
  const double plain_error = std::abs(plain_mean(0, 0) - truth);
  EXPECT_LT(robust_error, 0.2 * plain_error) << robust_error << " vs " << plain_error;
  EXPECT_LT(robust_error, 0.1);
  // The posterior weight marks the outlier.
  const Eigen::VectorXd weight = robust->leverage();
  ASSERT_EQ(weight.size(), 80);
  EXPECT_LT(weight[planted], 0.1);
  EXPECT_GT(weight.minCoeff(), 0.0);
  EXPECT_LE(weight.maxCoeff(), 1.0);
}

TEST(LearnerTest, StudentTGpWithLargeDofIsThePlainGp) {
  const OutlierData data = MakeOutlierData(60, 0, 3);
  const Eigen::MatrixXd grid = Grid(0.0, 10.0, 41);
  for (bool fit : {false, true}) {
    LearnerOptions options;
    options.fit_hyperparameters = fit;
    options.hyperparameters = Kernel::SquaredExponential(0.5, 1.0, 0.01);
    options.student_t_dof = 1e4;
    std::string error;
    auto robust = MakeLearner("LfD-RGP", options, &error);
    auto plain = MakeLearner("LfD-GP", options, &error);
    ASSERT_TRUE(robust->Fit(data.x, data.y, {}, &error)) << error;
    ASSERT_TRUE(plain->Fit(data.x, data.y, {}, &error)) << error;
    Eigen::MatrixXd robust_mean, plain_mean;
    ASSERT_TRUE(robust->Predict(grid, &robust_mean, &error)) << error;
    ASSERT_TRUE(plain->Predict(grid, &plain_mean, &error)) << error;
    // Fixed scale = the GP noise: the same model up to dof = 1e4. Fitted: the scale grid may move
    // sigma^2 by a factor of 2, which changes the smoother a little.
    EXPECT_LT((robust_mean - plain_mean).cwiseAbs().maxCoeff(), fit ? 0.05 : 1e-3) << fit;
  }
}

TEST(LearnerTest, LeverageMethodsReturnOneLeveragePerSampleInTheUnitInterval) {
  const OutlierData data = MakeOutlierData(60, 3, 5);
  for (const std::string name : {"RLfD-bin", "RLfD-l1"}) {
    std::string error;
    auto learner = MakeLearner(name, LearnerOptions(), &error);
    ASSERT_TRUE(learner->Fit(data.x, data.y, {}, &error)) << name << ": " << error;
    const Eigen::VectorXd g = learner->leverage();
    ASSERT_EQ(g.size(), 60) << name;
    EXPECT_GE(g.minCoeff(), 0.0) << name;
    EXPECT_LE(g.maxCoeff(), 1.0) << name;
    EXPECT_LT(g.minCoeff(), 1.0) << name << " flagged nothing";
    Eigen::MatrixXd mean;
    ASSERT_TRUE(learner->Predict(Grid(0.0, 10.0, 5), &mean, &error)) << error;
    EXPECT_TRUE(mean.allFinite()) << name;
  }
}

TEST(LearnerTest, ProximalVariantsTieLeveragesPerGroup) {
  const OutlierData data = MakeOutlierData(40, 2, 9);
  std::vector<int> groups(40);
  for (int i = 0; i < 40; ++i) groups[i] = i / 10;
  std::string error;
  auto learner = MakeLearner("RLfD-l1", LearnerOptions(), &error);
  ASSERT_TRUE(learner->Fit(data.x, data.y, groups, &error)) << error;
  const Eigen::VectorXd g = learner->leverage();
  for (int i = 0; i < 40; ++i) EXPECT_EQ(g[i], g[10 * groups[i]]) << i;
}

TEST(LearnerTest, EveryLearnerFitsTwoOutputsAndPredictsTheirShape) {
  const OutlierData data = MakeOutlierData(40, 2, 13);
  Eigen::MatrixXd y(40, 2);
  y << data.y, -2.0 * data.y;
  for (const std::string& name : LearnerNames()) {
    std::string error;
    auto learner = MakeLearner(name, LearnerOptions(), &error);
    ASSERT_TRUE(learner->Fit(data.x, y, {}, &error)) << name << ": " << error;
    Eigen::MatrixXd mean;
    ASSERT_TRUE(learner->Predict(Grid(0.0, 10.0, 7), &mean, &error)) << name << ": " << error;
    EXPECT_EQ(mean.rows(), 7) << name;
    EXPECT_EQ(mean.cols(), 2) << name;
    EXPECT_TRUE(mean.allFinite()) << name;
    EXPECT_EQ(learner->leverage().size(), 40) << name;
    EXPECT_FALSE(learner->Predict(Eigen::MatrixXd::Zero(3, 2), &mean, &error)) << name;
  }
}

TEST(LearnerTest, DenseOnlyBaselinesRefuseLargeProblemsWithAMessage) {
  const Eigen::MatrixXd x = Eigen::MatrixXd::Random(internal::kMaxDenseBaselineSamples + 1, 1);
  const Eigen::MatrixXd y = Eigen::MatrixXd::Random(x.rows(), 1);
  for (const std::string name : {"LfD-RGP", "RRP"}) {
    std::string error;
    auto learner = MakeLearner(name, LearnerOptions(), &error);
    EXPECT_FALSE(learner->Fit(x, y, {}, &error)) << name;
    EXPECT_NE(error.find("at most 5000"), std::string::npos) << name << ": " << error;
  }
}

// The dense baselines' jitter (LfD-RGP, RRP) is the first of 1e-10, 1e-9, ... 1e-4 times the mean
// of K's diagonal that factorises, added to a fresh copy of K: here 1e-6, as K's smallest
// eigenvalue is -3e-7 and the mean about 2/3.
TEST(LearnerTest, BaselineJitterIsTheFirstShareOfTheMeanDiagonalThatFactorises) {
  Eigen::MatrixXd K = Eigen::MatrixXd::Identity(3, 3);
  K(2, 2) = -3e-7;
  DenseCholesky cholesky;
  std::string error;
  ASSERT_TRUE(internal::FactorizeDenseWithJitter(K, &cholesky, &error));
  Eigen::MatrixXd jittered = K;
  jittered.diagonal().array() += 1e-10 * 10.0 * 10.0 * 10.0 * 10.0 * K.diagonal().mean();
  DenseCholesky reference;
  ASSERT_TRUE(reference.FactorizeDense(jittered, nullptr));
  EXPECT_EQ(cholesky.LogDeterminant(), reference.LogDeterminant());
  jittered = K;
  jittered.diagonal().array() += 1e-10 * 10.0 * 10.0 * 10.0 * K.diagonal().mean();
  EXPECT_FALSE(reference.FactorizeDense(jittered, nullptr));
}

// The jitter is a share of the mean diagonal even when that mean is 0, so a zero K stays
// unfactorisable (RetryWithJitter on its own would fall back to a scale of 1); the error is the
// factorisation's own. An empty K factorises at the first try.
TEST(LearnerTest, BaselineJitterOfAZeroMatrixIsZeroAndAnEmptyOneNeedsNone) {
  DenseCholesky cholesky;
  std::string error;
  EXPECT_FALSE(internal::FactorizeDenseWithJitter(Eigen::MatrixXd::Zero(2, 2), &cholesky, &error));
  EXPECT_NE(error.find("not positive definite"), std::string::npos) << error;
  EXPECT_EQ(error.find("jitter"), std::string::npos) << error;
  EXPECT_TRUE(internal::FactorizeDenseWithJitter(Eigen::MatrixXd(0, 0), &cholesky, &error));
}

// ARD: with an irrelevant second input, the fitted scale of that input grows far beyond the
// relevant one's, and the learners predict better than with one shared length scale.
TEST(LearnerArd, FitsOneScalePerInputAndIgnoresAnIrrelevantOne) {
  std::mt19937_64 engine(5);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.05);
  auto make = [&](int n, Eigen::MatrixXd* x, Eigen::MatrixXd* y) {
    x->resize(n, 2);
    y->resize(n, 1);
    for (int i = 0; i < n; ++i) {
      (*x)(i, 0) = uniform(engine);
      (*x)(i, 1) = uniform(engine);
      (*y)(i, 0) = std::sin(6.0 * (*x)(i, 0));
    }
  };
  Eigen::MatrixXd x, y, test_x, truth;
  make(120, &x, &y);
  for (int i = 0; i < y.rows(); ++i) y(i, 0) += normal(engine);
  make(200, &test_x, &truth);
  LearnerOptions options;
  options.ard = true;
  std::string error;
  internal::PlainGp gp;
  ASSERT_TRUE(gp.Fit(x, y, options, nullptr, &error)) << error;
  ASSERT_EQ(gp.kernel().input_scales().size(), 2u);
  EXPECT_GT(gp.kernel().input_scales()[1], 5.0 * gp.kernel().input_scales()[0]);
  for (const char* name : {"LfD-GP", "RLfD-bin"}) {
    double rmse[2];
    for (int ard = 0; ard < 2; ++ard) {
      LearnerOptions o;
      o.ard = ard == 1;
      std::unique_ptr<Learner> learner = MakeLearner(name, o, &error);
      ASSERT_TRUE(learner && learner->Fit(x, y, {}, &error)) << name << ": " << error;
      Eigen::MatrixXd mean;
      ASSERT_TRUE(learner->Predict(test_x, &mean, &error)) << error;
      rmse[ard] = std::sqrt((mean - truth).squaredNorm() / truth.rows());
    }
    EXPECT_LT(rmse[1], 0.8 * rmse[0]) << name << ": isotropic " << rmse[0] << ", ARD " << rmse[1];
  }
}

// Above the full-scale threshold the plain GP fits its hyperparameters on the leverage methods'
// subsample: the noise is the generating one, not the data-driven start's (before, the fit failed
// silently there and the start kernel was used).
TEST(LearnerTest, PlainGpFitsItsHyperparametersOnTheFullScalePath) {
  const int n = LikelihoodOptions().full_scale_above + 200;
  std::mt19937_64 engine(8);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  Eigen::MatrixXd x(n, 1), y(n, 1);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = uniform(engine);
    y(i, 0) = std::sin(6.0 * x(i, 0)) + normal(engine);
  }
  LearnerOptions options;
  const Kernel start = internal::LearnerStartKernel(options, x, y);
  internal::PlainGp gp;
  std::string error;
  ASSERT_TRUE(gp.Fit(x, y, options, nullptr, &error)) << error;
  EXPECT_NEAR(std::sqrt(gp.kernel().noise_variance()), 0.1, 0.01);
  EXPECT_GT(std::abs(std::log(gp.kernel().noise_variance() / start.noise_variance())), 0.1);
  Eigen::MatrixXd mean;
  ASSERT_TRUE(gp.Predict(x.topRows(200), &mean, nullptr, &error)) << error;
  const Eigen::MatrixXd truth = (6.0 * x.topRows(200).array()).sin().matrix();
  EXPECT_LT(std::sqrt((mean - truth).squaredNorm() / 200), 0.03);
}

}  // namespace
}  // namespace levgp
