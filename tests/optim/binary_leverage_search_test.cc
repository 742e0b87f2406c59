#include "levgp/optim/binary_leverage_search.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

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

TEST(BinaryLeverageSearch, DefaultOptionsAreValid) {
  std::string error;
  EXPECT_TRUE(BinaryLeverageSearch::Options().IsValid(&error)) << error;
}

}  // namespace
}  // namespace levgp
