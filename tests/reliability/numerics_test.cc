// Numerical trouble (issue 6): every case either works (finite results) or fails with a clear
// message; none crashes, hangs or returns NaN.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace {

struct Data {
  Eigen::MatrixXd x, y;
};

Data Field(int n, double x_scale, double y_scale, unsigned seed = 3) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.05);
  Data d{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, 1)};
  for (int i = 0; i < n; ++i) {
    const double a = u(engine), b = u(engine);
    d.x(i, 0) = x_scale * a;
    d.x(i, 1) = x_scale * b;
    d.y(i, 0) = y_scale * (std::sin(6.0 * a) * std::cos(4.0 * b) + noise(engine));
  }
  return d;
}

// Predicts at `x` into *prediction; the call must succeed and mean and variance be finite.
void PredictFinite(const LeveragedGP& model, const Eigen::MatrixXd& x, Prediction* prediction) {
  std::string error;
  ASSERT_TRUE(model.Predict(x, prediction, &error)) << error;
  EXPECT_TRUE(prediction->mean.allFinite());
  EXPECT_TRUE(prediction->variance.allFinite());
}

// A fit from the data-driven kernel (what the CLI does without --hyper), then a prediction at the
// training inputs; everything that comes back must be finite.
void ExpectFitWorks(const Data& d, KernelType type, FitMethod method = FitMethod::kBinary,
                    LeveragedGP::Summary* summary_out = nullptr) {
  LeveragedGP::Options options;
  options.search.method = method;
  options.hyperparameters.fit = true;
  LeveragedGP model(InitialKernel(type, d.x, d.y), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(model.Fit(d.x, d.y, &summary)) << summary.message;
  EXPECT_TRUE(std::isfinite(summary.final_objective));
  EXPECT_TRUE(std::isfinite(summary.final_log_marginal_likelihood));
  EXPECT_TRUE(model.leverage().allFinite());
  Prediction prediction;
  PredictFinite(model, d.x, &prediction);
  EXPECT_TRUE((prediction.variance.array() >= 0.0).all());
  EXPECT_TRUE(prediction.noisy_variance.allFinite());
  if (summary_out) *summary_out = summary;
}

TEST(Numerics, DuplicateInputsWork) {
  Data d = Field(40, 1.0, 1.0);
  // Every input twice, with different outputs: K without noise is singular.
  Data twice{Eigen::MatrixXd(80, 2), Eigen::MatrixXd(80, 1)};
  twice.x << d.x, d.x;
  twice.y << d.y, d.y.array() + 0.01;
  for (KernelType type : {KernelType::kSquaredExponential, KernelType::kWendland}) {
    ExpectFitWorks(twice, type);
    ExpectFitWorks(twice, type, FitMethod::kProximal);
  }
}

TEST(Numerics, AllInputsIdenticalWork) {
  Data d{Eigen::MatrixXd::Constant(25, 2, 0.5), Eigen::MatrixXd(25, 1)};
  for (int i = 0; i < 25; ++i) d.y(i, 0) = 0.1 * (i % 5);
  ExpectFitWorks(d, KernelType::kSquaredExponential);
  ExpectFitWorks(d, KernelType::kWendland);
}

TEST(Numerics, ConstantOutputsWork) {
  Data d = Field(30, 1.0, 1.0);
  for (double value : {0.0, 3.0, -1e6}) {
    d.y.setConstant(value);
    for (KernelType type : {KernelType::kSquaredExponential, KernelType::kWendland}) {
      ExpectFitWorks(d, type);
      ExpectFitWorks(d, type, FitMethod::kProximal);
    }
  }
}

TEST(Numerics, HugeAndTinyScalesWork) {
  for (double x_scale : {1e-8, 1.0, 1e8}) {
    for (double y_scale : {1e-8, 1.0, 1e8}) {
      SCOPED_TRACE("x scale " + std::to_string(x_scale) + ", y scale " + std::to_string(y_scale));
      const Data d = Field(40, x_scale, y_scale);
      ExpectFitWorks(d, KernelType::kSquaredExponential);
      ExpectFitWorks(d, KernelType::kWendland);
    }
  }
}

TEST(Numerics, HugeScalesKeepTheFitEquivariant) {
  // Scaling y by 1e8 scales the predictions by 1e8 and keeps the flagged set.
  const Data small = Field(40, 1.0, 1.0);
  Data big = small;
  big.y *= 1e8;
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  LeveragedGP a(InitialKernel(KernelType::kSquaredExponential, small.x, small.y), options);
  LeveragedGP b(InitialKernel(KernelType::kSquaredExponential, big.x, big.y), options);
  LeveragedGP::Summary sa, sb;
  ASSERT_TRUE(a.Fit(small.x, small.y, &sa)) << sa.message;
  ASSERT_TRUE(b.Fit(big.x, big.y, &sb)) << sb.message;
  EXPECT_EQ(a.leverage(), b.leverage());
  Prediction pa, pb;
  std::string error;
  ASSERT_TRUE(a.Predict(small.x, &pa, &error));
  ASSERT_TRUE(b.Predict(big.x, &pb, &error));
  EXPECT_LT((pa.mean * 1e8 - pb.mean).lpNorm<Eigen::Infinity>(),
            1e-3 * 1e8 * pa.mean.lpNorm<Eigen::Infinity>());
}

TEST(Numerics, ZeroNoiseWorksNegativeNoiseIsRefusedClearly) {
  const Data d = Field(20, 1.0, 1.0);
  {
    // w2 = 0: an interpolating GP; K may be singular to working precision, then jitter applies.
    LeveragedGP model(Kernel::SquaredExponential(1.0, 0.05, 0.0));
    LeveragedGP::Summary summary;
    ASSERT_TRUE(model.Fit(d.x, d.y, &summary)) << summary.message;
    EXPECT_TRUE(std::isfinite(summary.final_log_marginal_likelihood));
    Prediction prediction;
    PredictFinite(model, d.x, &prediction);
  }
  for (double noise :
       {-0.01, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    LeveragedGP model(Kernel::SquaredExponential(1.0, 0.05, noise));
    LeveragedGP::Summary summary;
    EXPECT_FALSE(model.Fit(d.x, d.y, &summary));
    EXPECT_NE(summary.message.find("noise variance w2"), std::string::npos) << summary.message;
    std::string error;
    EXPECT_FALSE(model.Condition(d.x, d.y, Eigen::VectorXd::Ones(20), &error));
    EXPECT_NE(error.find("noise variance w2"), std::string::npos) << error;
  }
}

TEST(Numerics, TinyNoiseOnSingularKUsesJitterAndSaysSo) {
  // Duplicated inputs with a noise of 1e-300: K is singular to working precision, the
  // factorisation retries with jitter, and the summary reports it.
  Data d = Field(20, 1.0, 1.0);
  Data twice{Eigen::MatrixXd(40, 2), Eigen::MatrixXd(40, 1)};
  twice.x << d.x, d.x;
  twice.y << d.y, d.y;
  for (SolverType solver : {SolverType::kDense, SolverType::kCholmod}) {
    LeveragedGP::Options options;
    options.likelihood.solver = solver;
    const Kernel kernel = solver == SolverType::kDense
                              ? Kernel::SquaredExponential(1.0, 0.05, 1e-300)
                              : Kernel::Wendland(1.0, 0.5, 1e-300);
    LeveragedGP model(kernel, options);
    LeveragedGP::Summary summary;
    ASSERT_TRUE(model.Fit(twice.x, twice.y, &summary)) << summary.message;
    EXPECT_GT(summary.jitter, 0.0);
    EXPECT_NE(summary.BriefReport().find("jitter"), std::string::npos);
    Prediction prediction;
    PredictFinite(model, twice.x, &prediction);
  }
}

TEST(Numerics, WendlandRadiusFromDiagonalToDense) {
  const Data d = Field(60, 1.0, 1.0);
  for (double radius : {1e-9, 0.2, 1e3}) {
    for (SolverType solver : {SolverType::kDense, SolverType::kCholmod, SolverType::kAuto}) {
      SCOPED_TRACE("radius " + std::to_string(radius));
      LeveragedGP::Options options;
      options.likelihood.solver = solver;
      LeveragedGP model(Kernel::Wendland(1.0, radius, 0.01), options);
      LeveragedGP::Summary summary;
      ASSERT_TRUE(model.Fit(d.x, d.y, &summary)) << summary.message;
      EXPECT_TRUE(std::isfinite(summary.final_log_marginal_likelihood));
      Prediction prediction;
      PredictFinite(model, d.x, &prediction);
    }
  }
  // Diagonal K: with the radius below every distance the likelihood is that of independent samples.
  MarginalLikelihood likelihood(d.x, d.y, Kernel::Wendland(1.0, 1e-9, 0.01), Modulation::kSmooth);
  LikelihoodEvaluation evaluation;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(60), true, true, &evaluation, &error));
  const double variance = 1.01;
  const double expected =
      -0.5 * d.y.squaredNorm() / variance - 0.5 * 60 * std::log(2.0 * M_PI * variance);
  EXPECT_NEAR(evaluation.log_marginal_likelihood, expected, 1e-9 * std::abs(expected));
  EXPECT_TRUE(evaluation.leverage_gradient.allFinite());
}

TEST(Numerics, OneSampleWorks) {
  Data d{Eigen::MatrixXd::Constant(1, 2, 0.3), Eigen::MatrixXd::Constant(1, 1, 2.0)};
  for (KernelType type : {KernelType::kSquaredExponential, KernelType::kWendland}) {
    ExpectFitWorks(d, type);
    ExpectFitWorks(d, type, FitMethod::kProximal);
  }
}

TEST(Numerics, NonFiniteValuesAreRefusedClearly) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (double bad : {nan, inf, -inf}) {
    Data d = Field(20, 1.0, 1.0);
    d.x(7, 1) = bad;
    LeveragedGP model(Kernel::SquaredExponential(1.0, 0.05, 0.01));
    LeveragedGP::Summary summary;
    EXPECT_FALSE(model.Fit(d.x, d.y, &summary));
    EXPECT_NE(summary.message.find("inputs contain a non-finite value"), std::string::npos);

    d = Field(20, 1.0, 1.0);
    d.y(3, 0) = bad;
    EXPECT_FALSE(model.Fit(d.x, d.y, &summary));
    EXPECT_NE(summary.message.find("outputs contain a non-finite value"), std::string::npos);

    d = Field(20, 1.0, 1.0);
    Eigen::VectorXd g = Eigen::VectorXd::Ones(20);
    g[4] = bad;
    std::string error;
    EXPECT_FALSE(model.Condition(d.x, d.y, g, &error));
    EXPECT_NE(error.find("leverages must lie in [-1, 1]"), std::string::npos) << error;

    LeveragedGP::Options options;
    options.search.start = StartRule::kGiven;
    LeveragedGP given(Kernel::SquaredExponential(1.0, 0.05, 0.01), options);
    EXPECT_FALSE(given.Fit(d.x, d.y, &summary, g));
    EXPECT_NE(summary.message.find("non-finite"), std::string::npos) << summary.message;

    MarginalLikelihood likelihood(d.x, d.y, Kernel::SquaredExponential(1.0, 0.05, 0.01),
                                  Modulation::kSmooth);
    LikelihoodEvaluation evaluation;
    EXPECT_FALSE(likelihood.Evaluate(g, true, true, &evaluation, &error));
    EXPECT_NE(error.find("non-finite"), std::string::npos) << error;

    ASSERT_TRUE(model.Condition(d.x, d.y, Eigen::VectorXd::Ones(20), &error)) << error;
    Eigen::MatrixXd test = d.x.topRows(2);
    test(1, 0) = bad;
    Prediction prediction;
    EXPECT_FALSE(model.Predict(test, &prediction, &error));
    EXPECT_NE(error.find("non-finite"), std::string::npos) << error;
  }
}

TEST(Numerics, MismatchedInitialLeverageIsRefused) {
  const Data d = Field(20, 1.0, 1.0);
  LeveragedGP::Options options;
  options.search.start = StartRule::kGiven;
  LeveragedGP model(Kernel::SquaredExponential(1.0, 0.05, 0.01), options);
  LeveragedGP::Summary summary;
  EXPECT_FALSE(model.Fit(d.x, d.y, &summary, Eigen::VectorXd::Ones(19)));
  EXPECT_NE(summary.message.find("19 entries for 20 samples"), std::string::npos)
      << summary.message;
}

TEST(Numerics, HugeHyperparametersStayFinite) {
  const Data d = Field(30, 1.0, 1.0);
  for (const Kernel& kernel :
       {Kernel::SquaredExponential(1e150, 1e-150, 1e-150),
        Kernel::SquaredExponential(1e-150, 1e150, 1e150), Kernel::Wendland(1e150, 1e150, 1e-150)}) {
    LeveragedGP model(kernel);
    LeveragedGP::Summary summary;
    if (model.Fit(d.x, d.y, &summary)) {
      EXPECT_TRUE(std::isfinite(summary.final_log_marginal_likelihood));
      Prediction prediction;
      std::string error;
      if (model.Predict(d.x, &prediction, &error)) {
        EXPECT_TRUE(prediction.mean.allFinite());
        EXPECT_TRUE(prediction.variance.allFinite());
      }
    } else {
      EXPECT_FALSE(summary.message.empty());
    }
  }
}

}  // namespace
}  // namespace levgp
