// Test support: points uniform on the unit cube, drawn row by row from one seeded mt19937, the
// inputs most kernel, neighbour-search and factorisation tests start from.
#ifndef LEVGP_TESTS_SUPPORT_RANDOM_POINTS_H_
#define LEVGP_TESTS_SUPPORT_RANDOM_POINTS_H_

#include <Eigen/Core>
#include <random>

namespace levgp {
namespace testing_support {

/// n x d points, uniform on [0, 1)^d.
inline Eigen::MatrixXd RandomPoints(int n, int d, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::MatrixXd points(n, d);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < d; ++k) points(i, k) = uniform(rng);
  return points;
}

}  // namespace testing_support
}  // namespace levgp

#endif  // LEVGP_TESTS_SUPPORT_RANDOM_POINTS_H_
