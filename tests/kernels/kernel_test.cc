// One property battery stamped out for every kernel: symmetry, positive semi-definiteness of the
// plain and the leveraged matrix, and analytic gradients against finite differences.
#include "levgp/kernels/kernel.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <random>

#include "levgp/kernels/kernel_matrix.h"
#include "support/random_points.h"

namespace levgp {
namespace {

struct KernelCase {
  const char* name;
  Kernel kernel;
  int dim;
};

Kernel WithArd(Kernel k, std::vector<double> scales) {
  k.set_input_scales(scales);
  return k;
}

std::vector<KernelCase> Cases() {
  return {
      {"se_1d", Kernel::SquaredExponential(1.3, 0.2, 0.01), 1},
      {"se_2d", Kernel::SquaredExponential(0.7, 0.05, 0.01), 2},
      {"se_ard_3d", WithArd(Kernel::SquaredExponential(1.0, 0.3, 0.01), {0.5, 1.5, 2.0}), 3},
      {"wendland_k0_2d", Kernel::Wendland(1.0, 0.6, 0.01, 0), 2},
      {"wendland_k1_2d", Kernel::Wendland(2.0, 0.5, 0.01, 1), 2},
      {"wendland_k2_3d", Kernel::Wendland(1.0, 0.8, 0.01, 2), 3},
      {"wendland_k3_1d", Kernel::Wendland(1.0, 0.4, 0.01, 3), 1},
      {"wendland_k1_5d", Kernel::Wendland(1.0, 1.2, 0.01, 1), 5},
      {"wendland_ard_2d", WithArd(Kernel::Wendland(1.0, 0.7, 0.01, 1), {0.8, 1.3}), 2},
      {"matern12_2d", Kernel::Matern(1.1, 0.09, 0.01, 0), 2},
      {"matern32_1d", Kernel::Matern(0.8, 0.3, 0.01, 1), 1},
      {"matern52_3d", Kernel::Matern(1.0, 0.2, 0.01, 2), 3},
      {"matern32_ard_2d", WithArd(Kernel::Matern(1.0, 0.1, 0.01, 1), {0.6, 1.7}), 2},
  };
}

class KernelProperties : public ::testing::TestWithParam<KernelCase> {};

using testing_support::RandomPoints;

TEST_P(KernelProperties, SymmetricAndPositiveSemiDefiniteWithRandomLeverages) {
  const KernelCase& c = GetParam();
  const Eigen::MatrixXd x = RandomPoints(60, c.dim, 3);
  KernelMatrix matrix(x, KernelMatrix::Storage::kDense, 1);
  Kernel noiseless = c.kernel;
  noiseless.set_noise_variance(0.0);
  matrix.SetKernel(noiseless);
  std::mt19937 engine(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
    Eigen::VectorXd g(60);
    for (int i = 0; i < 60; ++i) g[i] = u(engine);
    Eigen::MatrixXd K;
    matrix.AssembleDense(modulation, g, &K);
    EXPECT_LT((K - K.transpose()).norm(), 1e-14);
    const double smallest = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(K).eigenvalues()[0];
    EXPECT_GT(smallest, -1e-9 * K.norm()) << c.name << " " << ToString(modulation);
  }
}

TEST_P(KernelProperties, GradientMatchesFiniteDifferences) {
  const KernelCase& c = GetParam();
  const Eigen::MatrixXd x = RandomPoints(8, c.dim, 11) * 0.6;
  const int hyper = c.kernel.NumHyperparameters() - 1;
  std::vector<double> gradient(hyper);
  for (int a = 0; a < 8; ++a) {
    for (int b = a + 1; b < 8; ++b) {
      const Eigen::VectorXd xa = x.row(a).transpose(), xb = x.row(b).transpose();
      c.kernel.EvaluateWithGradient(xa.data(), xb.data(), c.dim, gradient.data());
      for (int h = 0; h < hyper; ++h) {
        const double step = 1e-6;
        Kernel plus = c.kernel, minus = c.kernel;
        Eigen::VectorXd lp = c.kernel.LogHyperparameters(), lm = lp;
        lp[h] += step;
        lm[h] -= step;
        plus.SetLogHyperparameters(lp);
        minus.SetLogHyperparameters(lm);
        const double fd = (plus.Evaluate(xa.data(), xb.data(), c.dim) -
                           minus.Evaluate(xa.data(), xb.data(), c.dim)) /
                          (2 * step);
        EXPECT_NEAR(gradient[h], fd, 1e-6 * (1.0 + std::abs(fd))) << c.name << " hyper " << h;
      }
    }
  }
}

TEST_P(KernelProperties, ProfileDerivativeMatchesFiniteDifferences) {
  const KernelCase& c = GetParam();
  for (double r : {0.05, 0.3, 0.55, 0.9, 1.4}) {
    const double fd =
        (c.kernel.Profile(r + 1e-6, c.dim) - c.kernel.Profile(r - 1e-6, c.dim)) / 2e-6;
    EXPECT_NEAR(c.kernel.ProfileDerivative(r, c.dim), fd, 1e-6) << c.name << " r " << r;
  }
  EXPECT_DOUBLE_EQ(c.kernel.Profile(0.0, c.dim), 1.0);
}

INSTANTIATE_TEST_SUITE_P(AllKernels, KernelProperties, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<KernelCase>& info) {
                           return std::string(info.param.name);
                         });

TEST(Kernel, WendlandMatchesThePapersClosedFormInTwoDimensions) {
  const Kernel k = Kernel::Wendland(2.0, 0.5, 0.0, 1);
  for (double r : {0.0, 0.1, 0.5, 0.99, 1.0, 1.5}) {
    const double expected = r < 1.0 ? std::pow(1 - r, 4) * (4 * r + 1) : 0.0;
    EXPECT_NEAR(k.Profile(r, 2), expected, 1e-15);
    const double x[2] = {0.0, 0.0}, y[2] = {0.5 * r, 0.0};
    EXPECT_NEAR(k.Evaluate(x, y, 2), 2.0 * expected, 1e-15);
  }
}

TEST(Kernel, SquaredExponentialIsEquationThree) {
  const Kernel k = Kernel::SquaredExponential(1.7, 0.09, 0.0);
  const double x[2] = {0.1, 0.2}, y[2] = {0.4, -0.1};
  EXPECT_NEAR(k.Evaluate(x, y, 2), 1.7 * std::exp(-0.5 * 0.18 / 0.09), 1e-15);
}

TEST(Kernel, MaternIsItsClosedForm) {
  // r = |x - y| / l with l = 0.3: nu = 1/2, 3/2, 5/2 (Rasmussen & Williams Eq. 4.17).
  const double x[2] = {0.1, 0.2}, y[2] = {0.4, -0.1};
  const double r = std::sqrt(0.18) / 0.3;
  const double expected[3] = {
      std::exp(-r), (1 + std::sqrt(3.0) * r) * std::exp(-std::sqrt(3.0) * r),
      (1 + std::sqrt(5.0) * r + 5.0 * r * r / 3) * std::exp(-std::sqrt(5.0) * r)};
  for (int s = 0; s < 3; ++s) {
    const Kernel k = Kernel::Matern(1.7, 0.09, 0.0, s);
    EXPECT_NEAR(k.Evaluate(x, y, 2), 1.7 * expected[s], 1e-15) << k.Name();
    EXPECT_FALSE(k.IsCompact());
    EXPECT_TRUE(std::isinf(k.SupportRadius()));
  }
  // Every nu is rougher than SE at the same length scale and approaches it as nu grows.
  const Kernel se = Kernel::SquaredExponential(1.7, 0.09, 0.0);
  EXPECT_LT(std::abs(Kernel::Matern(1.7, 0.09, 0.0, 2).Profile(0.5, 2) - se.Profile(0.5, 2)),
            std::abs(Kernel::Matern(1.7, 0.09, 0.0, 0).Profile(0.5, 2) - se.Profile(0.5, 2)));
}

TEST(Kernel, ModulationsAreTheirEquations) {
  EXPECT_NEAR(Modulate(Modulation::kSmooth, 0.2, 0.9), std::cos(M_PI / 2 * -0.7), 1e-15);
  EXPECT_NEAR(Modulate(Modulation::kLinear, 0.2, 0.9), 0.3, 1e-15);
  EXPECT_NEAR(Modulate(Modulation::kSmooth, -1.0, 1.0), -1.0, 1e-15);  // a negative example
  for (double a : {0.1, 0.4, 0.8}) {
    for (double b : {0.0, 0.5, 1.0}) {
      for (Modulation m : {Modulation::kSmooth, Modulation::kLinear}) {
        const double fd = (Modulate(m, a + 1e-7, b) - Modulate(m, a - 1e-7, b)) / 2e-7;
        EXPECT_NEAR(ModulateDerivative(m, a, b), fd, 1e-6);
      }
    }
  }
}

TEST(Kernel, ModulationTableAgreesWithTheDirectFormulas) {
  Eigen::VectorXd g(7);
  g << 0.0, 1.0, 0.3, 0.3 + 1e-12, 0.999, -1.0, 0.5;
  for (Modulation m : {Modulation::kSmooth, Modulation::kLinear}) {
    const ModulationTable table(m, g);
    for (int i = 0; i < g.size(); ++i) {
      for (int j = 0; j < g.size(); ++j) {
        EXPECT_NEAR(table.Value(i, j), Modulate(m, g[i], g[j]), 4e-16) << i << " " << j;
        EXPECT_NEAR(table.Derivative(i, j), ModulateDerivative(m, g[i], g[j]), 1e-15);
      }
      EXPECT_EQ(table.Derivative(i, i), 0.0);  // g = 1 stays stationary, exactly
    }
  }
}

TEST(Kernel, IsValidNamesTheBadField) {
  std::string error;
  EXPECT_FALSE(Kernel::SquaredExponential(-1.0, 1.0, 0.1).IsValid(2, &error));
  EXPECT_NE(error.find("g2"), std::string::npos);
  EXPECT_FALSE(Kernel::Wendland(1.0, 0.0, 0.1).IsValid(2, &error));
  EXPECT_NE(error.find("radius"), std::string::npos);
  EXPECT_FALSE(Kernel::Wendland(1.0, 1.0, 0.1, 4).IsValid(2, &error));
  EXPECT_NE(error.find("smoothness"), std::string::npos);
  EXPECT_FALSE(WithArd(Kernel::Wendland(1.0, 1.0, 0.1), {1.0}).IsValid(2, &error));
  EXPECT_NE(error.find("ARD"), std::string::npos);
  EXPECT_TRUE(Kernel::Wendland(1.0, 1.0, 0.1).IsValid(7, &error));
  EXPECT_FALSE(Kernel::Matern(1.0, 1.0, 0.1, 3).IsValid(2, &error));
  EXPECT_NE(error.find("Matern smoothness"), std::string::npos);
  EXPECT_FALSE(Kernel::Matern(1.0, 0.0, 0.1, 1).IsValid(2, &error));
  EXPECT_NE(error.find("l2"), std::string::npos);
}

TEST(Kernel, StringRoundTrips) {
  KernelType type;
  Modulation modulation;
  EXPECT_TRUE(FromString(ToString(KernelType::kWendland), &type));
  EXPECT_EQ(type, KernelType::kWendland);
  EXPECT_TRUE(FromString(ToString(Modulation::kLinear), &modulation));
  EXPECT_EQ(modulation, Modulation::kLinear);
  EXPECT_FALSE(FromString("gaussian", &type));
  int smoothness = -1;
  for (const Kernel& k :
       {Kernel::SquaredExponential(1, 1, 0), Kernel::Wendland(1, 1, 0, 1),
        Kernel::Matern(1, 1, 0, 0), Kernel::Matern(1, 1, 0, 1), Kernel::Matern(1, 1, 0, 2)}) {
    ASSERT_TRUE(KernelFromName(k.Name(), &type, &smoothness)) << k.Name();
    EXPECT_EQ(type, k.type());
    EXPECT_EQ(smoothness, k.smoothness());
  }
  EXPECT_EQ(Kernel::Matern(1, 1, 0, 0).Name(), "matern12");
  EXPECT_FALSE(KernelFromName("matern", &type, &smoothness));
  EXPECT_FALSE(KernelFromName("matern72", &type, &smoothness));
  EXPECT_FALSE(KernelFromName("auto", &type, &smoothness));
}

// A deferred B (DeferSparseBase: MUMPS's ranks hold it) is not built by SetKernel or by the
// diagonal, and once asked for it equals the eagerly built one, and stays current.
TEST(KernelMatrix, DeferredSparseBaseIsBuiltOnFirstUseAndThenKeptCurrent) {
  const Eigen::MatrixXd x = testing_support::RandomPoints(600, 2, 71);
  KernelMatrix eager(x, KernelMatrix::Storage::kSparse, 1);
  KernelMatrix deferred(x, KernelMatrix::Storage::kSparse, 1);
  deferred.DeferSparseBase();
  const Eigen::VectorXd leverage = Eigen::VectorXd::LinSpaced(600, 0.1, 1.0);
  bool changed = false;
  eager.SetKernel(Kernel::Wendland(1.0, 0.1, 0.02), &changed);
  deferred.SetKernel(Kernel::Wendland(1.0, 0.1, 0.02), &changed);
  EXPECT_TRUE(changed);
  deferred.SetKernel(Kernel::Wendland(2.0, 0.1, 0.03), &changed);
  EXPECT_FALSE(changed);  // the same support
  deferred.SetKernel(Kernel::Wendland(2.0, 0.12, 0.03), &changed);
  EXPECT_TRUE(changed);
  eager.SetKernel(Kernel::Wendland(2.0, 0.12, 0.03), &changed);
  EXPECT_EQ((deferred.SparseDiagonal(Modulation::kSmooth, leverage) -
             eager.SparseDiagonal(Modulation::kSmooth, leverage))
                .lpNorm<Eigen::Infinity>(),
            0.0);
  EXPECT_FALSE(deferred.sparse_base_built());
  const SparseMatrix& built = deferred.sparse_base();
  EXPECT_TRUE(deferred.sparse_base_built());
  ASSERT_EQ(built.nonZeros(), eager.sparse_base().nonZeros());
  EXPECT_EQ(SparseMatrix(built - eager.sparse_base()).norm(), 0.0);
  // From now on SetKernel keeps it current, with the exact pattern comparison.
  deferred.SetKernel(Kernel::Wendland(1.5, 0.08, 0.03), &changed);
  eager.SetKernel(Kernel::Wendland(1.5, 0.08, 0.03));
  EXPECT_TRUE(changed);
  EXPECT_EQ(SparseMatrix(deferred.sparse_base() - eager.sparse_base()).norm(), 0.0);
}

}  // namespace
}  // namespace levgp
