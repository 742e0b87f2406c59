// The nearest-neighbour model under mpirun: each rank evaluates a share of the conditionals and
// predicts a share of the points, and the result is the same to the bit as rank 0 alone.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/likelihood/vecchia_predictor.h"
#include "levgp/linalg/rank_tasks.h"
#include "support/likelihood_problem.h"

namespace levgp {
namespace {

using testing_support::Problem;
using testing_support::RandomLeverage;
using testing_support::RandomProblem;

TEST(VecchiaRanksTest, TheLikelihoodAndItsGradientsAreRankZerosToTheBit) {
  ASSERT_GT(RankCount(), 1) << "run under mpirun -np 2 or more";
  ASSERT_TRUE(RankTasksReachOtherRanks());
  const int n = 3000;  // 6 blocks of the schedule: both ranks hold some
  const Problem p = RandomProblem(n, 2, 2, 17);
  Kernel kernel = Kernel::Matern(1.0, 0.02, 0.05, 1);
  kernel.set_input_scales({1.0, 1.7});
  VecchiaOptions alone;
  alone.spread_over_ranks = false;
  VecchiaLikelihood spread(p.x, p.y, kernel, Modulation::kSmooth);
  VecchiaLikelihood root(p.x, p.y, kernel, Modulation::kSmooth, alone);
  const Eigen::VectorXd leverage = RandomLeverage(n, 5);
  std::string error;
  // Twice: the second evaluation finds the problem on the ranks already.
  for (int pass = 0; pass < 2; ++pass) {
    LikelihoodEvaluation a, b;
    ASSERT_TRUE(spread.Evaluate(leverage, true, true, &a, &error)) << error;
    ASSERT_TRUE(root.Evaluate(leverage, true, true, &b, &error)) << error;
    EXPECT_EQ(a.log_marginal_likelihood, b.log_marginal_likelihood);
    EXPECT_TRUE(a.leverage_gradient == b.leverage_gradient);
    EXPECT_TRUE(a.log_hyper_gradient == b.log_hyper_gradient);
    kernel.set_noise_variance(0.08);
    ASSERT_TRUE(spread.SetKernel(kernel, &error));
    ASSERT_TRUE(root.SetKernel(kernel, &error));
  }
  // Another problem replaces the ranks' copy.
  const Problem q = RandomProblem(1200, 2, 1, 18);
  VecchiaLikelihood other(q.x, q.y, kernel, Modulation::kLinear);
  VecchiaLikelihood other_root(q.x, q.y, kernel, Modulation::kLinear, alone);
  LikelihoodEvaluation a, b;
  ASSERT_TRUE(other.Evaluate(Eigen::VectorXd::Ones(1200), false, true, &a, &error)) << error;
  ASSERT_TRUE(other_root.Evaluate(Eigen::VectorXd::Ones(1200), false, true, &b, &error)) << error;
  EXPECT_EQ(a.log_marginal_likelihood, b.log_marginal_likelihood);
  EXPECT_TRUE(a.log_hyper_gradient == b.log_hyper_gradient);
}

TEST(VecchiaRanksTest, PredictionsAreRankZerosToTheBitAndFailuresNameThePoint) {
  const int n = 2000;
  const Problem p = RandomProblem(n, 2, 2, 23);
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.03, 0.05);
  Eigen::VectorXd leverage = Eigen::VectorXd::Ones(n);
  for (int i = 0; i < n; i += 9) leverage[i] = 0.0;
  VecchiaPredictor spread(p.x, p.y, leverage, kernel, Modulation::kSmooth, 40);
  VecchiaPredictor root(p.x, p.y, leverage, kernel, Modulation::kSmooth, 40);
  root.set_spread_over_ranks(false);
  std::vector<int> groups(n);
  for (int i = 0; i < n; ++i) groups[i] = i / 4;
  spread.set_groups(groups);
  root.set_groups(groups);
  Eigen::MatrixXd mean_a, mean_b;
  Eigen::VectorXd var_a, var_b;
  std::string error;
  ASSERT_TRUE(spread.Predict(p.x, groups, &mean_a, &var_a, &error)) << error;
  ASSERT_TRUE(root.Predict(p.x, groups, &mean_b, &var_b, &error)) << error;
  EXPECT_TRUE(mean_a == mean_b);
  EXPECT_TRUE(var_a == var_b);
  // Without variances, and without exclusions.
  ASSERT_TRUE(spread.Predict(p.x.topRows(501), {}, &mean_a, nullptr, &error)) << error;
  ASSERT_TRUE(root.Predict(p.x.topRows(501), {}, &mean_b, nullptr, &error)) << error;
  EXPECT_TRUE(mean_a == mean_b);
  // Zero noise and duplicated samples: a singular local covariance on the last rank's share.
  Eigen::MatrixXd x = p.x.topRows(200), y = p.y.topRows(200);
  x.row(199) = x.row(198);
  const Kernel noiseless = Kernel::SquaredExponential(1.0, 0.03, 0.0);
  VecchiaPredictor singular(x, y, Eigen::VectorXd::Ones(200), noiseless, Modulation::kSmooth, 5);
  int failed = -1;
  EXPECT_FALSE(singular.Predict(x.bottomRows(1), {}, &mean_a, &var_a, &error, {}, &failed));
  EXPECT_EQ(failed, 0);
  EXPECT_NE(error.find("test point 0"), std::string::npos) << error;
}

}  // namespace
}  // namespace levgp
