#include "levgp/linalg/cholmod_cholesky.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/factorization.h"
#include "support/kernel_lower.h"
#include "support/random_points.h"

namespace levgp {
namespace {

constexpr double kPi = 3.14159265358979323846;

using testing_support::RandomPoints;

// Support radius giving about `neighbours` points per ball on the unit square or cube.
double RadiusFor(int n, int d, double neighbours) {
  return d == 2 ? std::sqrt(neighbours / (kPi * n)) : std::cbrt(3.0 * neighbours / (4.0 * kPi * n));
}

// K's lower triangle by brute force (independent of NeighbourPattern).
using testing_support::KernelLower;

double RelativeError(const Eigen::MatrixXd& value, const Eigen::MatrixXd& reference) {
  return (value - reference).norm() / reference.norm();
}

double MaxRelativeError(const SparseMatrix& value, const SparseMatrix& reference) {
  EXPECT_EQ(value.nonZeros(), reference.nonZeros());
  double max_difference = 0.0, max_reference = 0.0;
  for (int j = 0; j < reference.outerSize(); ++j) {
    SparseMatrix::InnerIterator vit(value, j);
    for (SparseMatrix::InnerIterator rit(reference, j); rit; ++rit, ++vit) {
      EXPECT_TRUE(vit && vit.row() == rit.row()) << "pattern differs in column " << j;
      if (!vit) break;
      max_difference = std::max(max_difference, std::abs(vit.value() - rit.value()));
      max_reference = std::max(max_reference, std::abs(rit.value()));
    }
  }
  return max_difference / max_reference;
}

// Factorises with both backends and compares Solve (several right-hand sides), LogDeterminant and
// SparseInverseSubset of CHOLMOD against the dense reference.
void ExpectCholmodMatchesDense(const SparseMatrix& lower, CholmodCholesky* cholmod,
                               bool analyse = true) {
  std::string error;
  if (analyse) {
    ASSERT_TRUE(cholmod->AnalysePattern(lower, &error)) << error;
  }
  ASSERT_TRUE(cholmod->Factorize(lower, &error)) << error;
  DenseCholesky dense;
  ASSERT_TRUE(dense.AnalysePattern(lower, &error));
  ASSERT_TRUE(dense.Factorize(lower, &error)) << error;

  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  Eigen::MatrixXd rhs(lower.rows(), 3);
  for (int i = 0; i < rhs.size(); ++i) rhs.data()[i] = normal(rng);
  EXPECT_LT(RelativeError(cholmod->Solve(rhs), dense.Solve(rhs)), 1e-10);
  EXPECT_LT(RelativeError(cholmod->Solve(rhs.col(1)), dense.Solve(rhs.col(1))), 1e-10);
  // Many columns are solved in concurrent blocks of 50: the same answer, and each column the same
  // bits as when solved alone in a block of one.
  Eigen::MatrixXd many(lower.rows(), 123);
  for (int i = 0; i < many.size(); ++i) many.data()[i] = normal(rng);
  const Eigen::MatrixXd solved = cholmod->Solve(many);
  EXPECT_LT(RelativeError(solved, dense.Solve(many)), 1e-10);
  EXPECT_EQ(solved.col(7), cholmod->Solve(many.middleCols(0, 50)).col(7));
  EXPECT_EQ(solved.col(122), cholmod->Solve(many.middleCols(100, 23)).col(22));
  const double log_det = dense.LogDeterminant();
  EXPECT_NEAR(cholmod->LogDeterminant(), log_det, 1e-10 * std::max(1.0, std::abs(log_det)));
  EXPECT_LT(MaxRelativeError(cholmod->SparseInverseSubset(), dense.SparseInverseSubset()), 1e-10);
}

struct CloudCase {
  int n;
  int dim;
  double neighbours;
};

class CholmodWendlandTest : public ::testing::TestWithParam<CloudCase> {};

TEST_P(CholmodWendlandTest, MatchesDenseCholesky) {
  const CloudCase& c = GetParam();
  const Eigen::MatrixXd points = RandomPoints(c.n, c.dim, 100u + c.n + c.dim);
  const Kernel kernel = Kernel::Wendland(1.3, RadiusFor(c.n, c.dim, c.neighbours), 0.01);
  const SparseMatrix lower = KernelLower(points, kernel);
  CholmodCholesky cholmod;
  ExpectCholmodMatchesDense(lower, &cholmod);
  const FactorizationStats& stats = cholmod.stats();
  EXPECT_EQ(stats.ordering, "metis");
  EXPECT_EQ(stats.analyses, 1);
  EXPECT_EQ(stats.factorizations, 1);
  EXPECT_GE(stats.nnz_factor, lower.nonZeros());
  EXPECT_LE(stats.nnz_factor, static_cast<long long>(c.n) * (c.n + 1) / 2);
  EXPECT_GT(stats.flops, 0.0);
  // The larger clouds take the parallel selected inversion, so the comparison above covers it.
  if (omp_get_max_threads() > 1 && c.n >= 500) {
    EXPECT_GT(stats.inversion_subtrees, 1);
  }
}

INSTANTIATE_TEST_SUITE_P(Clouds, CholmodWendlandTest,
                         ::testing::Values(CloudCase{200, 2, 15}, CloudCase{500, 2, 30},
                                           CloudCase{800, 2, 30}, CloudCase{300, 3, 20},
                                           CloudCase{700, 3, 40}));

// The selected inversion runs disjoint subtrees of the elimination tree on several threads; the
// blocks are the same arithmetic in any schedule, so the result must be bit-identical to the
// serial one (and right).
TEST(CholmodCholeskyTest, ParallelSelectedInversionIsBitIdenticalToSerial) {
  const Eigen::MatrixXd points = RandomPoints(1500, 2, 5);
  const Kernel kernel = Kernel::Wendland(1.0, RadiusFor(1500, 2, 30), 0.01);
  const SparseMatrix lower = KernelLower(points, kernel);
  CholmodCholesky cholmod;
  std::string error;
  ASSERT_TRUE(cholmod.AnalysePattern(lower, &error)) << error;
  ASSERT_TRUE(cholmod.Factorize(lower, &error)) << error;
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const SparseMatrix serial = cholmod.SparseInverseSubset();
  EXPECT_EQ(cholmod.stats().inversion_subtrees, 0);
  for (int threads : {2, 3}) {
    omp_set_num_threads(threads);
    const SparseMatrix parallel = cholmod.SparseInverseSubset();
    EXPECT_GT(cholmod.stats().inversion_subtrees, 1) << threads << " threads";
    ASSERT_EQ(parallel.nonZeros(), serial.nonZeros());
    EXPECT_TRUE(
        std::equal(serial.valuePtr(), serial.valuePtr() + serial.nonZeros(), parallel.valuePtr()))
        << threads << " threads";
  }
  omp_set_num_threads(saved);
  // Right as well as reproducible: the Clouds cases compare the (parallel) inversion with dense.
}

class CholmodOrderingTest : public ::testing::TestWithParam<CholmodCholesky::Ordering> {};

TEST_P(CholmodOrderingTest, EveryOrderingIsCorrectAndRecorded) {
  const Eigen::MatrixXd points = RandomPoints(400, 2, 5u);
  const SparseMatrix lower =
      KernelLower(points, Kernel::Wendland(1.0, RadiusFor(400, 2, 25), 0.05));
  CholmodCholesky cholmod(GetParam());
  ExpectCholmodMatchesDense(lower, &cholmod);
  EXPECT_EQ(cholmod.stats().ordering, CholmodCholesky::ToString(GetParam()));
}

INSTANTIATE_TEST_SUITE_P(Orderings, CholmodOrderingTest,
                         ::testing::Values(CholmodCholesky::Ordering::kMetis,
                                           CholmodCholesky::Ordering::kNestedDissection,
                                           CholmodCholesky::Ordering::kAmd));

TEST(CholmodCholeskyTest, RefactorisationReusesTheAnalysis) {
  const int n = 600;
  const Eigen::MatrixXd points = RandomPoints(n, 2, 11u);
  const double radius = RadiusFor(n, 2, 30);
  const SparseMatrix first = KernelLower(points, Kernel::Wendland(1.0, radius, 0.01));
  CholmodCholesky cholmod;
  ExpectCholmodMatchesDense(first, &cholmod);

  // New hyperparameters and leverages, same support radius: same pattern, new Eigen object.
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::VectorXd leverage(n);
  for (int i = 0; i < n; ++i) leverage[i] = uniform(rng);
  const SparseMatrix second = KernelLower(points, Kernel::Wendland(2.5, radius, 0.3), leverage);
  ASSERT_EQ(second.nonZeros(), first.nonZeros());
  ASSERT_GT((Eigen::MatrixXd(second) - Eigen::MatrixXd(first)).norm(), 1.0);
  ExpectCholmodMatchesDense(second, &cholmod, /*analyse=*/false);
  EXPECT_EQ(cholmod.stats().analyses, 1);
  EXPECT_EQ(cholmod.stats().factorizations, 2);
}

// Several far-apart clusters: a block-diagonal K, so the elimination forest has many roots (every
// root supernode has no rows below it), plus an isolated point (a 1 x 1 block).
TEST(CholmodCholeskyTest, BlockDiagonalAndTinyMatrices) {
  Eigen::MatrixXd points = RandomPoints(301, 2, 14u);
  for (int i = 0; i < 300; ++i) points(i, 0) += 3.0 * (i % 3);
  points.row(300) << -10.0, -10.0;
  CholmodCholesky clusters;
  ExpectCholmodMatchesDense(KernelLower(points, Kernel::Wendland(1.0, 0.2, 0.02)), &clusters);

  CholmodCholesky single;
  ExpectCholmodMatchesDense(KernelLower(points.topRows(1), Kernel::Wendland(2.0, 0.2, 0.5)),
                            &single);
  EXPECT_NEAR(single.LogDeterminant(), std::log(2.5), 1e-15);
}

TEST(CholmodCholeskyTest, RejectsAPatternOtherThanTheAnalysedOne) {
  const Eigen::MatrixXd points = RandomPoints(200, 2, 12u);
  const SparseMatrix narrow = KernelLower(points, Kernel::Wendland(1.0, 0.05, 0.01));
  const SparseMatrix wide = KernelLower(points, Kernel::Wendland(1.0, 0.1, 0.01));
  CholmodCholesky cholmod;
  std::string error;
  EXPECT_FALSE(cholmod.Factorize(narrow, &error));
  EXPECT_NE(error.find("AnalysePattern"), std::string::npos) << error;
  ASSERT_TRUE(cholmod.AnalysePattern(narrow, &error)) << error;
  EXPECT_FALSE(cholmod.Factorize(wide, &error));
  EXPECT_NE(error.find("pattern"), std::string::npos) << error;
  EXPECT_TRUE(std::isnan(cholmod.LogDeterminant()));
}

TEST(CholmodCholeskyTest, FailureIsSilentOnStderr) {
  const Eigen::MatrixXd points = RandomPoints(300, 2, 13u);
  SparseMatrix lower = KernelLower(points, Kernel::Wendland(1.0, RadiusFor(300, 2, 20), 0.01));
  lower.coeffRef(42, 42) = -1.0;
  CholmodCholesky cholmod;
  std::string error;
  ASSERT_TRUE(cholmod.AnalysePattern(lower, &error));
  ::testing::internal::CaptureStderr();
  const bool ok = cholmod.Factorize(lower, &error);
  const std::string printed = ::testing::internal::GetCapturedStderr();
  EXPECT_FALSE(ok);
  EXPECT_EQ(printed, "");
}

// ---------------------------------------------------------------------------------------------
// The failure contract, for both backends.

class BackendTest : public ::testing::TestWithParam<SolverType> {};

// A negative diagonal entry at column c leaves every leading block without c positive definite,
// so the factorisation fails exactly when c is eliminated, in any ordering.
TEST_P(BackendTest, NotPositiveDefiniteNamesTheColumnAndRecovers) {
  const int n = 250;
  const Eigen::MatrixXd points = RandomPoints(n, 2, 21u);
  const SparseMatrix good = KernelLower(points, Kernel::Wendland(1.0, RadiusFor(n, 2, 20), 0.01));
  SparseMatrix bad = good;
  bad.coeffRef(137, 137) = -1.0;
  std::unique_ptr<Factorization> factorization = Factorization::Create(GetParam());
  std::string error;
  ASSERT_TRUE(factorization->AnalysePattern(good, &error)) << error;
  EXPECT_FALSE(factorization->Factorize(bad, &error));
  EXPECT_NE(error.find("not positive definite"), std::string::npos) << error;
  EXPECT_NE(error.find("column 137"), std::string::npos) << error;

  // The same (symbolic) factorisation takes good values again.
  error.clear();
  ASSERT_TRUE(factorization->Factorize(good, &error)) << error;
  const Eigen::VectorXd rhs = Eigen::VectorXd::LinSpaced(n, -1.0, 2.0);
  const Eigen::VectorXd x = factorization->Solve(rhs);
  const Eigen::VectorXd residual = good.selfadjointView<Eigen::Lower>() * x - rhs;
  EXPECT_LT(residual.norm() / rhs.norm(), 1e-12);
  EXPECT_EQ(factorization->stats().analyses, 1);
}

// Exact duplicates without noise make K singular: three copies of one far-away point give the
// block g2 * ones(3, 3), whose second pivot is exactly zero.
TEST_P(BackendTest, JitterRecoversDuplicatePoints) {
  const int n = 300;
  Eigen::MatrixXd points = RandomPoints(n, 2, 22u);
  for (int k = 0; k < 3; ++k) points.row(10 + 50 * k) << 5.0, 5.0;
  const SparseMatrix lower =
      KernelLower(points, Kernel::Wendland(1.0, RadiusFor(n, 2, 20), /*noise_variance=*/0.0));
  std::unique_ptr<Factorization> factorization = Factorization::Create(GetParam());
  std::string error;
  ASSERT_TRUE(factorization->AnalysePattern(lower, &error));
  EXPECT_FALSE(factorization->Factorize(lower, &error));

  double jitter = -1.0;
  ASSERT_TRUE(FactorizeWithJitter(factorization.get(), lower, &jitter, &error)) << error;
  EXPECT_GT(jitter, 0.0);
  EXPECT_LE(jitter, 1e-4);
  SparseMatrix shifted = lower;
  for (int j = 0; j < n; ++j) shifted.coeffRef(j, j) += jitter;
  DenseCholesky dense;
  ASSERT_TRUE(dense.Factorize(shifted, &error)) << error;
  EXPECT_NEAR(factorization->LogDeterminant(), dense.LogDeterminant(),
              1e-8 * std::abs(dense.LogDeterminant()));
  EXPECT_EQ(factorization->stats().analyses, 1);
}

INSTANTIATE_TEST_SUITE_P(Backends, BackendTest,
                         ::testing::Values(SolverType::kDense, SolverType::kCholmod),
                         [](const ::testing::TestParamInfo<SolverType>& info) {
                           return std::string(ToString(info.param));
                         });

}  // namespace
}  // namespace levgp
