#include "levgp/linalg/dense_cholesky.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <random>

namespace levgp {
namespace {

// diag(K^-1) from the squared column norms of L^-1 equals the diagonal of the full inverse.
TEST(DenseCholesky, InverseDiagonalEqualsTheInversesDiagonal) {
  std::mt19937 engine(2);
  std::normal_distribution<double> normal(0.0, 1.0);
  const int n = 70;
  Eigen::MatrixXd a(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) a(i, j) = normal(engine);
  const Eigen::MatrixXd K = a * a.transpose() + 0.1 * Eigen::MatrixXd::Identity(n, n);
  DenseCholesky cholesky;
  ASSERT_TRUE(cholesky.FactorizeDense(K, nullptr));
  const Eigen::VectorXd expected = K.inverse().diagonal();
  const Eigen::VectorXd diagonal = cholesky.InverseDiagonal();
  ASSERT_EQ(diagonal.size(), n);
  for (int i = 0; i < n; ++i) EXPECT_NEAR(diagonal[i], expected[i], 1e-9 * expected[i]) << i;
  EXPECT_LT((cholesky.Inverse().diagonal() - expected).norm(), 1e-9 * expected.norm());
}

}  // namespace
}  // namespace levgp
