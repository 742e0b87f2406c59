#include "levgp/linalg/sparse_inverse_subset.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <random>
#include <stdexcept>
#include <vector>

namespace levgp {
namespace {

// Dense unit lower L with the given pattern -> sparse with the diagonal first in each column.
SparseMatrix ToSparseUnitLower(const Eigen::MatrixXd& unit_lower, const Eigen::MatrixXi& mask) {
  const int n = static_cast<int>(unit_lower.rows());
  std::vector<Eigen::Triplet<double>> triplets;
  for (int j = 0; j < n; ++j) {
    triplets.emplace_back(j, j, 1.0);
    for (int i = j + 1; i < n; ++i)
      if (mask(i, j)) triplets.emplace_back(i, j, unit_lower(i, j));
  }
  SparseMatrix sparse(n, n);
  sparse.setFromTriplets(triplets.begin(), triplets.end());
  sparse.makeCompressed();
  return sparse;
}

// Closes a lower-triangular pattern under the elimination tree (symbolic Cholesky): for each column
// j, its rows below the first one (its parent) are added to the parent's column.
Eigen::MatrixXi SymbolicClosure(Eigen::MatrixXi mask) {
  const int n = static_cast<int>(mask.rows());
  for (int j = 0; j < n; ++j) {
    int parent = -1;
    for (int i = j + 1; i < n; ++i) {
      if (!mask(i, j)) continue;
      if (parent < 0) {
        parent = i;
      } else {
        mask(i, parent) = 1;
      }
    }
  }
  return mask;
}

void ExpectMatchesDenseInverse(const SparseMatrix& unit_lower, const Eigen::VectorXd& diagonal,
                               double tolerance) {
  const Eigen::MatrixXd L = Eigen::MatrixXd(unit_lower);
  const Eigen::MatrixXd K = L * diagonal.asDiagonal() * L.transpose();
  const Eigen::MatrixXd inverse = K.inverse();
  const SparseMatrix z = TakahashiInverseSubset(unit_lower, diagonal);
  ASSERT_EQ(z.nonZeros(), unit_lower.nonZeros());
  const double scale = inverse.cwiseAbs().maxCoeff();
  for (int j = 0; j < z.outerSize(); ++j) {
    SparseMatrix::InnerIterator lit(unit_lower, j);
    for (SparseMatrix::InnerIterator it(z, j); it; ++it, ++lit) {
      ASSERT_EQ(it.row(), lit.row()) << "index arrays must be those of L";
      EXPECT_NEAR(it.value(), inverse(it.row(), j), tolerance * scale)
          << "entry (" << it.row() << ", " << j << ")";
    }
  }
}

// 4 x 4 by hand: the arrow matrix with L = [1; a 1; 0 0 1; b c d 1] (closed: column 0 has rows 1,
// 3, column 1 has row 3).
TEST(TakahashiInverseSubsetTest, HandMadeArrow) {
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(4, 4);
  L(1, 0) = 0.5;
  L(3, 0) = -0.25;
  L(3, 1) = 0.75;
  L(3, 2) = 2.0;
  Eigen::MatrixXi mask = (L.array() != 0.0).cast<int>();
  const Eigen::VectorXd D = Eigen::Vector4d(2.0, 1.0, 4.0, 0.5);
  ExpectMatchesDenseInverse(ToSparseUnitLower(L, mask), D, 1e-13);
}

// Diagonal L: Z = D^-1 exactly.
TEST(TakahashiInverseSubsetTest, DiagonalFactor) {
  const Eigen::VectorXd D = Eigen::Vector3d(2.0, 4.0, 8.0);
  SparseMatrix identity(3, 3);
  identity.setIdentity();
  const SparseMatrix z = TakahashiInverseSubset(identity, D);
  EXPECT_EQ(z.coeff(0, 0), 0.5);
  EXPECT_EQ(z.coeff(1, 1), 0.25);
  EXPECT_EQ(z.coeff(2, 2), 0.125);
}

class RandomTakahashiTest : public ::testing::TestWithParam<double> {};

// Random closed patterns of several densities, including the full (dense) one.
TEST_P(RandomTakahashiTest, MatchesDenseInverse) {
  const double density = GetParam();
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::bernoulli_distribution keep(density);
  for (int n : {1, 2, 7, 40, 120}) {
    Eigen::MatrixXi mask = Eigen::MatrixXi::Zero(n, n);
    for (int j = 0; j < n; ++j)
      for (int i = j + 1; i < n; ++i) mask(i, j) = keep(rng) ? 1 : 0;
    mask = SymbolicClosure(mask);
    Eigen::MatrixXd L = Eigen::MatrixXd::Identity(n, n);
    for (int j = 0; j < n; ++j)
      for (int i = j + 1; i < n; ++i)
        if (mask(i, j)) L(i, j) = 0.3 * uniform(rng);
    Eigen::VectorXd D(n);
    for (int j = 0; j < n; ++j) D[j] = 1.0 + 0.5 * uniform(rng);
    SCOPED_TRACE(n);
    ExpectMatchesDenseInverse(ToSparseUnitLower(L, mask), D, 1e-11);
  }
}

INSTANTIATE_TEST_SUITE_P(Densities, RandomTakahashiTest, ::testing::Values(0.02, 0.1, 0.5, 1.0));

TEST(TakahashiInverseSubsetTest, RejectsAPatternThatIsNotClosed) {
  // Column 0 has rows 1 and 2, but column 1 lacks row 2: Z_21 is needed and not stored.
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(3, 3);
  L(1, 0) = 0.5;
  L(2, 0) = 0.5;
  const Eigen::MatrixXi mask = (L.array() != 0.0).cast<int>();
  EXPECT_THROW(TakahashiInverseSubset(ToSparseUnitLower(L, mask), Eigen::Vector3d::Ones()),
               std::invalid_argument);
}

TEST(TakahashiInverseSubsetTest, RejectsAMissingDiagonal) {
  SparseMatrix strictly_lower(2, 2);
  strictly_lower.insert(1, 0) = 1.0;
  strictly_lower.insert(1, 1) = 1.0;
  strictly_lower.makeCompressed();
  EXPECT_THROW(TakahashiInverseSubset(strictly_lower, Eigen::Vector2d::Ones()),
               std::invalid_argument);
}

}  // namespace
}  // namespace levgp
