// The exact set gain (src/optim/set_flip_gain.cc), through its public entry
// BinaryLeverageSearch::SetFlipGains (the helper itself is not exported from the library).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "levgp/optim/binary_leverage_search.h"

namespace levgp {
namespace {

// The set gain against direct evaluation of F, for sets inside one block and for mixed sets, on
// the dense reference and on CHOLMOD (Wendland kernel).
class SetFlipGainTest : public ::testing::TestWithParam<SolverType> {};

TEST_P(SetFlipGainTest, EqualsTheDirectChangeOfTheObjective) {
  const int n = 60;
  std::mt19937 engine(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.1);
  for (int outputs : {1, 2}) {
    Eigen::MatrixXd x(n, 2), y(n, outputs);
    for (int i = 0; i < n; ++i) {
      x(i, 0) = u(engine);
      x(i, 1) = u(engine);
      for (int o = 0; o < outputs; ++o) y(i, o) = std::sin(4.0 * x(i, 0) + o) + noise(engine);
    }
    LikelihoodOptions options;
    options.solver = GetParam();
    const Kernel kernel = GetParam() == SolverType::kDense
                              ? Kernel::SquaredExponential(1.0, 0.03, 0.02)
                              : Kernel::Wendland(1.0, 0.35, 0.02);
    MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth, options);
    ASSERT_EQ(likelihood.is_sparse(), GetParam() == SolverType::kCholmod);
    const double lambda = 0.7;
    auto F = [&](const Eigen::VectorXd& at) {
      LikelihoodEvaluation e;
      std::string error;
      EXPECT_TRUE(likelihood.Evaluate(at, false, false, &e, &error)) << error;
      return -e.log_marginal_likelihood + lambda * (at.array() < 0.5).count();
    };
    std::bernoulli_distribution zero(0.3);
    for (int labelling = 0; labelling < 3; ++labelling) {
      Eigen::VectorXd g(n);
      for (int i = 0; i < n; ++i) g[i] = zero(engine) ? 0.0 : 1.0;
      // Random sets of 1 to 6 members: pure ones (all in S or all in O) and mixed ones.
      std::vector<std::vector<int>> sets;
      std::vector<int> order(n);
      for (int i = 0; i < n; ++i) order[i] = i;
      for (int s = 0; s < 12; ++s) {
        std::shuffle(order.begin(), order.end(), engine);
        const int size = 1 + s % 6;
        std::vector<int> set;
        const bool pure = s % 3 != 0;
        for (int i : order) {
          if (static_cast<int>(set.size()) == size) break;
          if (!pure || set.empty() || g[i] == g[set[0]]) set.push_back(i);
        }
        sets.push_back(set);
      }
      const double base = F(g);
      const Eigen::VectorXd changes =
          BinaryLeverageSearch::SetFlipGains(likelihood, g, lambda, sets);
      for (size_t s = 0; s < sets.size(); ++s) {
        Eigen::VectorXd flipped = g;
        for (int i : sets[s]) flipped[i] = 1.0 - flipped[i];
        const double direct = F(flipped) - base;
        EXPECT_NEAR(changes[s], direct, 1e-8 * (1.0 + std::abs(direct)))
            << "set " << s << " of size " << sets[s].size() << ", labelling " << labelling;
        // Alone, a set takes the sparse path's per-set solves instead of the shared products.
        F(g);
        const Eigen::VectorXd alone =
            BinaryLeverageSearch::SetFlipGains(likelihood, g, lambda, {sets[s]});
        EXPECT_NEAR(alone[0], direct, 1e-8 * (1.0 + std::abs(direct))) << "set " << s << " alone";
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Solvers, SetFlipGainTest,
                         ::testing::Values(SolverType::kDense, SolverType::kCholmod));

}  // namespace
}  // namespace levgp
