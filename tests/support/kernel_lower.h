// Test support: the lower triangle of a compact kernel's K = B + w2 I by brute force over all
// pairs, the reference the CHOLMOD and MUMPS tests factorise.
#ifndef LEVGP_TESTS_SUPPORT_KERNEL_LOWER_H_
#define LEVGP_TESTS_SUPPORT_KERNEL_LOWER_H_

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <cmath>
#include <vector>

#include "levgp/kernels/kernel.h"

namespace levgp {
namespace testing_support {

/// K's lower triangle on the pairs inside the support radius; with `leverage`, modulated by the
/// smooth cos(pi/2 (g_i - g_j)).
inline Eigen::SparseMatrix<double> KernelLower(
    const Eigen::MatrixXd& points, const Kernel& kernel,
    const Eigen::VectorXd& leverage = Eigen::VectorXd()) {
  constexpr double kPi = 3.14159265358979323846;
  const int n = static_cast<int>(points.rows());
  const int d = static_cast<int>(points.cols());
  std::vector<Eigen::Triplet<double>> triplets;
  std::vector<double> x(d), y(d);
  for (int j = 0; j < n; ++j) {
    for (int k = 0; k < d; ++k) x[k] = points(j, k);
    for (int i = j; i < n; ++i) {
      if (i > j && (points.row(i) - points.row(j)).norm() >= kernel.support_radius()) continue;
      for (int k = 0; k < d; ++k) y[k] = points(i, k);
      double value = kernel.Evaluate(x.data(), y.data(), d);
      if (leverage.size() > 0) value *= std::cos(0.5 * kPi * (leverage[i] - leverage[j]));
      if (i == j) value += kernel.noise_variance();
      triplets.emplace_back(i, j, value);
    }
  }
  Eigen::SparseMatrix<double> lower(n, n);
  lower.setFromTriplets(triplets.begin(), triplets.end());
  lower.makeCompressed();
  return lower;
}

}  // namespace testing_support
}  // namespace levgp

#endif  // LEVGP_TESTS_SUPPORT_KERNEL_LOWER_H_
