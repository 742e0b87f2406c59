#include "levgp/optim/binary_leverage_search.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace levgp {
namespace {

struct Data {
  Eigen::MatrixXd x, y;
};

Data Field(int n, int d, int outputs, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  Data data{Eigen::MatrixXd(n, d), Eigen::MatrixXd(n, outputs)};
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < d; ++j) data.x(i, j) = u(engine);
    for (int o = 0; o < outputs; ++o)
      data.y(i, o) = std::sin(5.0 * data.x(i, 0) + o) + normal(engine);
  }
  return data;
}

Eigen::VectorXd RandomBinary(int n, double share_zero, unsigned seed) {
  std::mt19937 engine(seed);
  std::bernoulli_distribution zero(share_zero);
  Eigen::VectorXd g(n);
  for (int i = 0; i < n; ++i) g[i] = zero(engine) ? 0.0 : 1.0;
  return g;
}

// The flip gains are exact on the dense path: each equals F(flipped) - F(g) evaluated directly.
TEST(BinaryLeverageSearch, FlipGainsEqualTheObjectiveChange) {
  for (int outputs : {1, 2}) {
    const Data data = Field(40, 2, outputs, 3);
    MarginalLikelihood likelihood(data.x, data.y, Kernel::SquaredExponential(1.0, 0.05, 0.02),
                                  Modulation::kSmooth);
    const Eigen::VectorXd g = RandomBinary(40, 0.25, 4);
    const double lambda = 1.5;
    auto F = [&](const Eigen::VectorXd& at) {
      LikelihoodEvaluation e;
      std::string error;
      EXPECT_TRUE(likelihood.Evaluate(at, false, false, &e, &error));
      return -e.log_marginal_likelihood + lambda * (at.array() < 0.5).count();
    };
    const double base = F(g);
    std::vector<int> all(40);
    for (int k = 0; k < 40; ++k) all[k] = k;
    const Eigen::VectorXd gains = BinaryLeverageSearch::FlipGains(likelihood, g, lambda, all);
    for (int k = 0; k < 40; ++k) {
      Eigen::VectorXd flipped = g;
      flipped[k] = 1.0 - flipped[k];
      const double direct = F(flipped) - base;
      F(g);  // restore the factorisation FlipGains reads
      EXPECT_NEAR(gains[k], direct, 1e-7 * (1.0 + std::abs(direct))) << "sample " << k;
    }
  }
}

// On the sparse path the other block's variance conditions on neighbours only, an upper bound of
// the exact one, so the gain differs from the exact one only where that block's conditioning does.
TEST(BinaryLeverageSearch, SparseFlipGainsAreCloseToTheExactOnes) {
  const Data data = Field(300, 2, 1, 5);
  const Kernel kernel = Kernel::Wendland(1.0, 0.12, 0.02);
  LikelihoodOptions dense_options, sparse_options;
  dense_options.solver = SolverType::kDense;
  sparse_options.solver = SolverType::kCholmod;
  MarginalLikelihood dense(data.x, data.y, kernel, Modulation::kSmooth, dense_options);
  MarginalLikelihood sparse(data.x, data.y, kernel, Modulation::kSmooth, sparse_options);
  const Eigen::VectorXd g = RandomBinary(300, 0.15, 6);
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(dense.Evaluate(g, false, false, &e, &error));
  ASSERT_TRUE(sparse.Evaluate(g, false, false, &e, &error));
  std::vector<int> all(300);
  for (int k = 0; k < 300; ++k) all[k] = k;
  const Eigen::VectorXd exact = BinaryLeverageSearch::FlipGains(dense, g, 2.0, all);
  const Eigen::VectorXd local = BinaryLeverageSearch::FlipGains(sparse, g, 2.0, all);
  int same_sign = 0;
  for (int k = 0; k < 300; ++k) same_sign += (exact[k] < 0) == (local[k] < 0);
  EXPECT_GE(same_sign, 294);
  EXPECT_LT((exact - local).cwiseAbs().mean(), 0.05);
}

// The sparse round (MarginalLikelihood::ScoreBlockMoves) screens before it scores: every sample
// whose gain is negative must come back, with the gain FlipGains computes, and nothing else; the
// screen must also have ruled out most samples (or it saves nothing).
TEST(BinaryLeverageSearch, SparseRoundKeepsEveryNegativeGain) {
  const int n = 600;
  Data data = Field(n, 2, 2, 15);
  for (int k = 0; k < n; k += 13) data.y.row(k).array() += 2.0;
  const Kernel kernel = Kernel::Wendland(1.0, 0.12, 0.02);
  LikelihoodOptions options;
  options.solver = SolverType::kCholmod;
  MarginalLikelihood sparse(data.x, data.y, kernel, Modulation::kSmooth, options);
  const Eigen::VectorXd g = RandomBinary(n, 0.1, 16);
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(sparse.Evaluate(g, false, false, &e, &error)) << error;
  std::vector<int> all(n);
  for (int k = 0; k < n; ++k) all[k] = k;
  const double lambda = 1.0;
  const Eigen::VectorXd gains = BinaryLeverageSearch::FlipGains(sparse, g, lambda, all);
  BlockMoveQuery query;
  query.lambda = lambda;
  query.below = 0.0;
  BlockMoves moves;
  ASSERT_TRUE(sparse.ScoreBlockMoves(query, &moves, &error)) << error;
  std::vector<int> negative;
  for (int k = 0; k < n; ++k)
    if (gains[k] < 0.0) negative.push_back(k);
  EXPECT_EQ(moves.samples, negative);
  ASSERT_EQ(moves.gains.size(), static_cast<Eigen::Index>(moves.samples.size()));
  for (size_t t = 0; t < moves.samples.size(); ++t)
    EXPECT_EQ(moves.gains[static_cast<Eigen::Index>(t)], gains[moves.samples[t]]);
  EXPECT_GT(negative.size(), 20u);
  EXPECT_LT(moves.screened, n / 3);
  // Not before an Evaluate, and not off the sparse path.
  MarginalLikelihood fresh(data.x, data.y, kernel, Modulation::kSmooth, options);
  EXPECT_FALSE(fresh.ScoreBlockMoves(query, &moves, &error));
  options.solver = SolverType::kDense;
  MarginalLikelihood dense(data.x, data.y, kernel, Modulation::kSmooth, options);
  ASSERT_TRUE(dense.Evaluate(g, false, false, &e, &error)) << error;
  EXPECT_FALSE(dense.ScoreBlockMoves(query, &moves, &error));
}

TEST(BinaryLeverageSearch, FindsPlantedOutliersAndLowersTheObjective) {
  Data data = Field(120, 1, 1, 8);
  const std::vector<int> planted = {10, 50, 90};
  for (int k : planted) data.y(k, 0) += 2.5;
  MarginalLikelihood likelihood(data.x, data.y, Kernel::SquaredExponential(0.5, 0.04, 0.01),
                                Modulation::kSmooth);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(120);
  BinaryLeverageSearch::Summary summary;
  BinaryLeverageSearch().Search(&likelihood, &g, &summary);
  ASSERT_TRUE(summary.success) << summary.message;
  for (int k : planted) EXPECT_EQ(g[k], 0.0) << "planted outlier " << k;
  EXPECT_LE(summary.flagged, 5);
  EXPECT_LT(summary.final_objective, summary.initial_objective);
  // The likelihood is left with the kernel it came with.
  EXPECT_DOUBLE_EQ(likelihood.kernel().noise_variance(), 0.01);
}

// A small problem with tied leverages: 6 groups of 3-5 samples spread over [0, 1] (each like a
// demonstration), two of which read a shifted curve.
struct GroupedProblem {
  Eigen::MatrixXd x, y;
  std::vector<int> groups;
  std::vector<std::vector<int>> members;
};

GroupedProblem Grouped(unsigned seed) {
  const std::vector<int> sizes = {3, 4, 5, 4, 3, 5};
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  GroupedProblem p;
  const int n = 24;
  p.x.resize(n, 1);
  p.y.resize(n, 1);
  p.members.resize(sizes.size());
  int i = 0;
  for (size_t group = 0; group < sizes.size(); ++group) {
    for (int k = 0; k < sizes[group]; ++k, ++i) {
      p.x(i, 0) = u(engine);
      p.y(i, 0) =
          std::sin(6.0 * p.x(i, 0)) + normal(engine) + (group == 1 || group == 4 ? 1.2 : 0.0);
      p.groups.push_back(static_cast<int>(group) * 7 + 3);  // ids need not be contiguous
      p.members[group].push_back(i);
    }
  }
  return p;
}

class BinaryGroupsTest : public ::testing::TestWithParam<SolverType> {
 protected:
  Kernel TestKernel() const {
    return GetParam() == SolverType::kDense ? Kernel::SquaredExponential(1.0, 0.02, 0.01)
                                            : Kernel::Wendland(1.0, 0.4, 0.01);
  }
  LikelihoodOptions Options() const {
    LikelihoodOptions options;
    options.solver = GetParam();
    return options;
  }
};

// Every group's set gain equals the direct change of F at several labellings, and the search ends
// at the brute-force optimum of the 2^6 tied labellings.
TEST_P(BinaryGroupsTest, SetGainsAndSearchMatchBruteForce) {
  const GroupedProblem p = Grouped(21);
  MarginalLikelihood likelihood(p.x, p.y, TestKernel(), Modulation::kSmooth, Options());
  ASSERT_EQ(likelihood.is_sparse(), GetParam() == SolverType::kCholmod);
  const double lambda = 2.0;
  auto F = [&](const Eigen::VectorXd& at) {
    LikelihoodEvaluation e;
    std::string error;
    EXPECT_TRUE(likelihood.Evaluate(at, false, false, &e, &error)) << error;
    return -e.log_marginal_likelihood + lambda * (at.array() < 0.5).count();
  };
  const int groups = static_cast<int>(p.members.size());
  auto labelling = [&](int mask) {
    Eigen::VectorXd g(p.x.rows());
    for (int group = 0; group < groups; ++group)
      for (int i : p.members[group]) g[i] = (mask >> group) & 1 ? 0.0 : 1.0;
    return g;
  };
  double best = 1e300;
  int best_mask = -1;
  std::vector<double> all(1 << groups);
  for (int mask = 0; mask < (1 << groups); ++mask) {
    all[mask] = F(labelling(mask));
    if (all[mask] < best) {
      best = all[mask];
      best_mask = mask;
    }
  }
  for (int mask : {0, 5, 18, 63, best_mask}) {
    const Eigen::VectorXd g = labelling(mask);
    F(g);
    const Eigen::VectorXd gains =
        BinaryLeverageSearch::SetFlipGains(likelihood, g, lambda, p.members);
    for (int group = 0; group < groups; ++group) {
      const double direct = all[mask ^ (1 << group)] - all[mask];
      EXPECT_NEAR(gains[group], direct, 1e-8 * (1.0 + std::abs(direct)))
          << "group " << group << " at labelling " << mask;
    }
  }
  // The planted groups are the optimum here (so the search is expected to find it).
  ASSERT_EQ(best_mask, (1 << 1) | (1 << 4));
  BinaryLeverageSearch::Summary summary;
  Eigen::VectorXd g = Eigen::VectorXd::Ones(p.x.rows());
  BinaryLeverageSearch(lambda).Search(&likelihood, &g, &summary, p.groups);
  ASSERT_TRUE(summary.success) << summary.message;
  EXPECT_EQ(summary.units, groups);
  for (int i = 0; i < g.size(); ++i) EXPECT_EQ(g[i], labelling(best_mask)[i]) << "sample " << i;
  EXPECT_NEAR(summary.final_objective, best, 1e-9 * (1.0 + std::abs(best)));
}

INSTANTIATE_TEST_SUITE_P(Solvers, BinaryGroupsTest,
                         ::testing::Values(SolverType::kDense, SolverType::kCholmod));

// Six noisy copies of one 1-D curve and two of another, each a group: the good ones end at exactly
// 1 and the foreign ones at exactly 0, every member of a group alike.
TEST(BinaryLeverageSearch, TiedDemonstrationsKeepTheGoodAndDropTheForeign) {
  const int demos = 8, points = 25;
  std::mt19937 engine(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.08);
  Eigen::MatrixXd x(demos * points, 1), y(demos * points, 1);
  std::vector<int> groups;
  for (int demo = 0; demo < demos; ++demo) {
    const bool foreign = demo == 2 || demo == 6;
    for (int k = 0; k < points; ++k) {
      const int i = demo * points + k;
      x(i, 0) = u(engine);
      const double t = x(i, 0);
      y(i, 0) = (foreign ? std::cos(5.0 * t) : std::sin(2.0 * M_PI * t)) + normal(engine);
      groups.push_back(demo);
    }
  }
  MarginalLikelihood likelihood(x, y, Kernel::SquaredExponential(1.0, 0.01, 0.0064),
                                Modulation::kSmooth);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(x.rows());
  BinaryLeverageSearch::Summary summary;
  BinaryLeverageSearch().Search(&likelihood, &g, &summary, groups);
  ASSERT_TRUE(summary.success) << summary.message;
  for (int i = 0; i < g.size(); ++i) {
    const int demo = i / points;
    EXPECT_EQ(g[i], demo == 2 || demo == 6 ? 0.0 : 1.0) << "sample " << i << " of demo " << demo;
  }
  EXPECT_EQ(summary.flagged, 2 * points);
}

TEST(BinaryLeverageSearch, RejectsBadGroups) {
  const Data data = Field(10, 1, 1, 2);
  MarginalLikelihood likelihood(data.x, data.y, Kernel::SquaredExponential(1.0, 0.05, 0.01),
                                Modulation::kSmooth);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(10);
  BinaryLeverageSearch::Summary summary;
  BinaryLeverageSearch().Search(&likelihood, &g, &summary, {0, 0, 1});
  EXPECT_FALSE(summary.success);
  EXPECT_NE(summary.message.find("3 ids for 10 samples"), std::string::npos) << summary.message;
  std::vector<int> negative(10, 0);
  negative[2] = -2;
  BinaryLeverageSearch().Search(&likelihood, &g, &summary, negative);
  EXPECT_FALSE(summary.success);
  EXPECT_NE(summary.message.find("groups[2]"), std::string::npos) << summary.message;
}

TEST(BinaryLeverageSearch, DefaultOptionsAreValid) {
  std::string error;
  EXPECT_TRUE(BinaryLeverageSearch::Options().IsValid(&error)) << error;
}

}  // namespace
}  // namespace levgp
