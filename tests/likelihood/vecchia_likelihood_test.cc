#include "levgp/likelihood/vecchia_likelihood.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "levgp/likelihood/marginal_likelihood.h"
#include "support/likelihood_problem.h"

namespace levgp {
namespace {

using testing_support::Problem;
using testing_support::RandomLeverage;
using testing_support::RandomProblem;

Kernel Ard(Kernel k, std::vector<double> s) {
  k.set_input_scales(s);
  return k;
}

struct Case {
  const char* name;
  Kernel kernel;
  Modulation modulation;
  int dim;
  int outputs;
};

std::vector<Case> Cases() {
  return {
      {"se", Kernel::SquaredExponential(1.3, 0.08, 0.05), Modulation::kSmooth, 2, 1},
      {"matern12", Kernel::Matern(0.9, 0.2, 0.02, 0), Modulation::kSmooth, 2, 2},
      {"matern32_ard", Ard(Kernel::Matern(1.1, 0.1, 0.03, 1), {1.0, 2.5}), Modulation::kSmooth, 2,
       1},
      {"matern52_3d", Kernel::Matern(0.7, 0.15, 0.04, 2), Modulation::kLinear, 3, 1},
      {"wendland", Kernel::Wendland(1.0, 0.6, 0.05, 1), Modulation::kSmooth, 2, 1},
  };
}

class VecchiaCase : public ::testing::TestWithParam<Case> {};

// Conditioned on every earlier sample, the product of conditionals is the joint density: the
// value and both gradients equal the dense likelihood's, under any ordering.
TEST_P(VecchiaCase, WithAllEarlierSamplesEqualsTheDenseLikelihood) {
  const Case& c = GetParam();
  const int n = 60;
  const Problem p = RandomProblem(n, c.dim, c.outputs, 11);
  const Eigen::VectorXd g = RandomLeverage(n, 12);
  LikelihoodOptions dense_options;
  dense_options.solver = SolverType::kDense;
  MarginalLikelihood dense(p.x, p.y, c.kernel, c.modulation, dense_options);
  LikelihoodEvaluation reference;
  std::string error;
  ASSERT_TRUE(dense.Evaluate(g, true, true, &reference, &error)) << error;
  for (VecchiaOrdering ordering :
       {VecchiaOrdering::kMaxMin, VecchiaOrdering::kRandom, VecchiaOrdering::kGiven}) {
    VecchiaOptions options;
    options.neighbours = n;
    options.ordering = ordering;
    VecchiaLikelihood vecchia(p.x, p.y, c.kernel, c.modulation, options);
    LikelihoodEvaluation got;
    ASSERT_TRUE(vecchia.Evaluate(g, true, true, &got, &error)) << error;
    EXPECT_NEAR(got.log_marginal_likelihood, reference.log_marginal_likelihood,
                1e-10 * std::abs(reference.log_marginal_likelihood))
        << ToString(ordering);
    ASSERT_EQ(got.leverage_gradient.size(), n);
    ASSERT_EQ(got.log_hyper_gradient.size(), reference.log_hyper_gradient.size());
    EXPECT_LT((got.leverage_gradient - reference.leverage_gradient).lpNorm<Eigen::Infinity>(),
              1e-8 * (1.0 + reference.leverage_gradient.lpNorm<Eigen::Infinity>()));
    EXPECT_LT((got.log_hyper_gradient - reference.log_hyper_gradient).lpNorm<Eigen::Infinity>(),
              1e-8 * (1.0 + reference.log_hyper_gradient.lpNorm<Eigen::Infinity>()));
  }
}

// With few neighbours the approximation differs from the dense likelihood, and its own gradient
// must still be its derivative: central differences in every leverage and log hyperparameter.
TEST_P(VecchiaCase, GradientsMatchFiniteDifferencesWithFewNeighbours) {
  const Case& c = GetParam();
  const int n = 40;
  const Problem p = RandomProblem(n, c.dim, c.outputs, 21);
  const Eigen::VectorXd g = RandomLeverage(n, 22);
  VecchiaOptions options;
  options.neighbours = 4;
  VecchiaLikelihood vecchia(p.x, p.y, c.kernel, c.modulation, options);
  LikelihoodEvaluation at;
  std::string error;
  ASSERT_TRUE(vecchia.Evaluate(g, true, true, &at, &error)) << error;
  auto value = [&](const Eigen::VectorXd& leverage) {
    LikelihoodEvaluation e;
    std::string why;
    EXPECT_TRUE(vecchia.Evaluate(leverage, false, false, &e, &why)) << why;
    return e.log_marginal_likelihood;
  };
  const double h = 1e-6;
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd up = g, down = g;
    up[k] += h;
    down[k] -= h;
    const double fd = (value(up) - value(down)) / (2 * h);
    EXPECT_NEAR(at.leverage_gradient[k], fd, 1e-6 * (1.0 + std::abs(fd))) << "leverage " << k;
  }
  const Eigen::VectorXd log_hyper = c.kernel.LogHyperparameters();
  for (int j = 0; j < log_hyper.size(); ++j) {
    double sides[2];
    for (int side = 0; side < 2; ++side) {
      Eigen::VectorXd shifted = log_hyper;
      shifted[j] += side == 0 ? h : -h;
      Kernel k = c.kernel;
      k.SetLogHyperparameters(shifted);
      ASSERT_TRUE(vecchia.SetKernel(k));
      sides[side] = value(g);
    }
    ASSERT_TRUE(vecchia.SetKernel(c.kernel));
    const double fd = (sides[0] - sides[1]) / (2 * h);
    EXPECT_NEAR(at.log_hyper_gradient[j], fd, 1e-6 * (1.0 + std::abs(fd)))
        << c.kernel.HyperparameterNames()[j];
  }
  // And the approximation is an approximation: not the dense value.
  LikelihoodOptions dense_options;
  dense_options.solver = SolverType::kDense;
  MarginalLikelihood dense(p.x, p.y, c.kernel, c.modulation, dense_options);
  LikelihoodEvaluation reference;
  ASSERT_TRUE(dense.Evaluate(g, false, false, &reference, &error)) << error;
  EXPECT_GT(std::abs(reference.log_marginal_likelihood - at.log_marginal_likelihood), 1e-8);
}

INSTANTIATE_TEST_SUITE_P(Kernels, VecchiaCase, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<Case>& info) {
                           return std::string(info.param.name);
                         });

// Blocks of fixed size summed in block order: one thread and two give the same bits.
TEST(VecchiaLikelihoodTest, ThreadCountsGiveTheSameBits) {
  const int n = 3000;
  const Problem p = RandomProblem(n, 2, 1, 31);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(n);
  for (int i = 0; i < n; i += 7) g[i] = 0.0;
  const Kernel kernel = Kernel::Matern(1.0, 0.01, 0.09, 1);
  VecchiaOptions one, two;
  one.threads = 1;
  two.threads = 2;
  VecchiaLikelihood a(p.x, p.y, kernel, Modulation::kSmooth, one);
  VecchiaLikelihood b(p.x, p.y, kernel, Modulation::kSmooth, two);
  LikelihoodEvaluation ea, eb;
  std::string error;
  ASSERT_TRUE(a.Evaluate(g, true, true, &ea, &error)) << error;
  ASSERT_TRUE(b.Evaluate(g, true, true, &eb, &error)) << error;
  EXPECT_EQ(ea.log_marginal_likelihood, eb.log_marginal_likelihood);
  EXPECT_TRUE(ea.leverage_gradient == eb.leverage_gradient);
  EXPECT_TRUE(ea.log_hyper_gradient == eb.log_hyper_gradient);
}

TEST(VecchiaLikelihoodTest, RefusesAWrongLeverageAndStopsWhenAsked) {
  const Problem p = RandomProblem(2000, 2, 1, 41);
  VecchiaOptions options;
  bool stop = false;
  options.should_stop = [&stop] { return stop; };
  VecchiaLikelihood vecchia(p.x, p.y, Kernel::SquaredExponential(1.0, 0.05, 0.1),
                            Modulation::kSmooth, options);
  LikelihoodEvaluation e;
  std::string error;
  EXPECT_FALSE(vecchia.Evaluate(Eigen::VectorXd::Ones(5), false, false, &e, &error));
  EXPECT_NE(error.find("leverage has 5 entries"), std::string::npos) << error;
  stop = true;
  EXPECT_FALSE(vecchia.Evaluate(Eigen::VectorXd::Ones(2000), false, false, &e, &error));
  EXPECT_EQ(error, kCancelledMessage);
}

}  // namespace
}  // namespace levgp
