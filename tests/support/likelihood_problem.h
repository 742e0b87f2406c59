// Test support: the small random regression problem and leverages that the likelihood tests of
// every approximation (dense, CHOLMOD, nearest-neighbour) are checked on.
#ifndef LEVGP_TESTS_SUPPORT_LIKELIHOOD_PROBLEM_H_
#define LEVGP_TESTS_SUPPORT_LIKELIHOOD_PROBLEM_H_

#include <Eigen/Core>
#include <cmath>
#include <random>

namespace levgp {
namespace testing_support {

struct Problem {
  Eigen::MatrixXd x;
  Eigen::MatrixXd y;
};

/// n points uniform on [0, 1)^d, m outputs sin(4 x_1 + o) + N(0, 0.3^2).
inline Problem RandomProblem(int n, int d, int m, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Problem p{Eigen::MatrixXd(n, d), Eigen::MatrixXd(n, m)};
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < d; ++j) p.x(i, j) = u(engine);
    for (int o = 0; o < m; ++o) p.y(i, o) = std::sin(4.0 * p.x(i, 0) + o) + 0.3 * normal(engine);
  }
  return p;
}

/// n distinct-enough leverages uniform in [0.05, 0.95) (the linear modulation's kink is at
/// g_i = g_j).
inline Eigen::VectorXd RandomLeverage(int n, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.05, 0.95);
  Eigen::VectorXd g(n);
  for (int i = 0; i < n; ++i) g[i] = u(engine);
  return g;
}

}  // namespace testing_support
}  // namespace levgp

#endif  // LEVGP_TESTS_SUPPORT_LIKELIHOOD_PROBLEM_H_
