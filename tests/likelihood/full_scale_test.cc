// The full-scale approximation against a dense reference built from its own definition:
// B = Q + (B_se - Q) o T with Q from the inducing rows, K = M o B + w2 I, factorised densely.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>
#include <vector>

#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {
namespace {

struct Data {
  Eigen::MatrixXd x, y;
};

Data Field(int n, int outputs, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Data data{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, outputs)};
  for (int i = 0; i < n; ++i) {
    data.x(i, 0) = u(engine);
    data.x(i, 1) = u(engine);
    for (int o = 0; o < outputs; ++o)
      data.y(i, o) =
          std::sin(5.0 * data.x(i, 0) + o) * std::cos(3.0 * data.x(i, 1)) + 0.1 * normal(engine);
  }
  return data;
}

LikelihoodOptions FullScale(int inducing, double neighbours) {
  LikelihoodOptions options;
  options.solver = SolverType::kFullScale;
  options.full_scale.inducing_points = inducing;
  options.full_scale.taper_neighbours = neighbours;
  return options;
}

// The approximated B between any two points, written from the definition: Q from the inducing
// rows (with the 1e-8 g2 jitter the construction starts with), the taper of the matrix.
Eigen::MatrixXd ReferenceCross(const KernelMatrix& matrix, const Eigen::MatrixXd& a,
                               const Eigen::MatrixXd& b) {
  const Kernel& kernel = matrix.kernel();
  const Eigen::MatrixXd& x = matrix.inputs();
  const std::vector<int>& inducing = matrix.inducing();
  const int m = static_cast<int>(inducing.size());
  auto k = [&](const Eigen::VectorXd& p, const Eigen::VectorXd& q) {
    return kernel.Evaluate(p.data(), q.data(), static_cast<int>(p.size()));
  };
  Eigen::MatrixXd kmm(m, m), kma(m, a.rows()), kmb(m, b.rows());
  for (int r = 0; r < m; ++r) {
    const Eigen::VectorXd xr = x.row(inducing[r]).transpose();
    for (int c = 0; c < m; ++c) kmm(r, c) = k(xr, x.row(inducing[c]).transpose());
    for (int c = 0; c < a.rows(); ++c) kma(r, c) = k(xr, a.row(c).transpose());
    for (int c = 0; c < b.rows(); ++c) kmb(r, c) = k(xr, b.row(c).transpose());
  }
  kmm.diagonal().array() += 1e-8 * kernel.signal_variance();
  const Eigen::MatrixXd Q = kma.transpose() * kmm.llt().solve(kmb);
  Eigen::MatrixXd B(a.rows(), b.rows());
  for (int i = 0; i < a.rows(); ++i) {
    for (int j = 0; j < b.rows(); ++j) {
      const Eigen::VectorXd p = a.row(i).transpose(), q = b.row(j).transpose();
      const double t = matrix.taper().Evaluate(p.data(), q.data(), 2);
      B(i, j) = Q(i, j) + (k(p, q) - Q(i, j)) * t;
    }
  }
  return B;
}

struct Reference {
  Eigen::MatrixXd K, inverse, alpha;
  double log_likelihood;
};

Reference Dense(const Eigen::MatrixXd& B, const Eigen::VectorXd& g, double noise,
                const Eigen::MatrixXd& y) {
  const int n = static_cast<int>(B.rows());
  Reference r;
  r.K.resize(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      r.K(i, j) = std::cos(0.5 * M_PI * (g[i] - g[j])) * B(i, j) + (i == j ? noise : 0.0);
  const Eigen::LLT<Eigen::MatrixXd> llt(r.K);
  r.inverse = llt.solve(Eigen::MatrixXd::Identity(n, n));
  r.alpha = llt.solve(y);
  const double log_det = 2.0 * Eigen::MatrixXd(llt.matrixL()).diagonal().array().log().sum();
  r.log_likelihood = -0.5 * (y.array() * r.alpha.array()).sum() - 0.5 * y.cols() * log_det -
                     0.5 * n * y.cols() * std::log(2.0 * M_PI);
  return r;
}

// Eq. (8) on the dense reference.
Eigen::VectorXd DenseLeverageGradient(const Reference& r, const Eigen::MatrixXd& B,
                                      const Eigen::VectorXd& g, int outputs) {
  const int n = static_cast<int>(B.rows());
  const Eigen::MatrixXd W = 0.5 * r.alpha * r.alpha.transpose() - 0.5 * outputs * r.inverse;
  Eigen::VectorXd gradient = Eigen::VectorXd::Zero(n);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      gradient[k] += 2.0 * W(k, j) * ModulateDerivative(Modulation::kSmooth, g[k], g[j]) * B(k, j);
  return gradient;
}

TEST(FullScale, MatchesDenseReferenceAtAnyLeverage) {
  const Data data = Field(240, 2, 3);
  // The approximation is the kernel's: the rough Matern 1/2 as well as SE.
  for (const Kernel& kernel :
       {Kernel::SquaredExponential(1.3, 0.04, 0.02), Kernel::Matern(1.3, 0.04, 0.02, 0)}) {
    SCOPED_TRACE(kernel.Name());
    MarginalLikelihood likelihood(data.x, data.y, kernel, Modulation::kSmooth, FullScale(30, 15));
    ASSERT_TRUE(likelihood.is_full_scale());
    const Eigen::MatrixXd B = ReferenceCross(likelihood.kernel_matrix(), data.x, data.x);
    // The matrix's own entries are the definition.
    for (int i = 0; i < 240; i += 17)
      for (int j = 0; j < 240; j += 13)
        EXPECT_NEAR(likelihood.kernel_matrix().BaseEntry(i, j), B(i, j), 1e-9);
    // A block of any rows (repeats included) from one product equals the entries.
    const std::vector<int> rows = {3, 17, 18, 200, 17, 64, 239, 0, 121};
    Eigen::MatrixXd block;
    likelihood.kernel_matrix().BaseBlock(rows, &block);
    ASSERT_EQ(block.rows(), static_cast<Eigen::Index>(rows.size()));
    for (size_t p = 0; p < rows.size(); ++p)
      for (size_t q = 0; q < rows.size(); ++q)
        EXPECT_NEAR(block(p, q), B(rows[p], rows[q]), 1e-9) << p << " " << q;
    std::mt19937 engine(5);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    Eigen::VectorXd continuous(240), binary = Eigen::VectorXd::Ones(240);
    for (int i = 0; i < 240; ++i) continuous[i] = u(engine);
    for (int i = 0; i < 240; i += 7) binary[i] = 0.0;
    for (const Eigen::VectorXd& g :
         {Eigen::VectorXd(Eigen::VectorXd::Ones(240)), binary, continuous}) {
      const Reference r = Dense(B, g, kernel.noise_variance(), data.y);
      LikelihoodEvaluation evaluation;
      std::string error;
      ASSERT_TRUE(likelihood.Evaluate(g, true, false, &evaluation, &error)) << error;
      EXPECT_NEAR(evaluation.log_marginal_likelihood, r.log_likelihood,
                  1e-9 * std::abs(r.log_likelihood));
      EXPECT_LT((likelihood.alpha() - r.alpha).norm(), 1e-8 * r.alpha.norm());
      EXPECT_LT((likelihood.factorization().InverseDiagonal() - r.inverse.diagonal()).norm(),
                1e-8 * r.inverse.diagonal().norm());
      const Eigen::VectorXd reference = DenseLeverageGradient(r, B, g, 2);
      EXPECT_LE((evaluation.leverage_gradient - reference).norm(), 1e-8 * reference.norm() + 1e-12)
          << evaluation.leverage_gradient.head(5).transpose() << " vs "
          << reference.head(5).transpose();
      // K^-1 on the taper's pattern.
      const SparseMatrix subset = likelihood.factorization().SparseInverseSubset();
      for (int j = 0; j < subset.outerSize(); j += 11)
        for (SparseMatrix::InnerIterator it(subset, j); it; ++it)
          EXPECT_NEAR(it.value(), r.inverse(it.row(), j), 1e-8 * r.inverse.diagonal().maxCoeff());
    }
  }
}

TEST(FullScale, LeverageGradientMatchesFiniteDifferences) {
  const Data data = Field(120, 1, 9);
  const Kernel kernel = Kernel::SquaredExponential(0.8, 0.02, 0.05);
  MarginalLikelihood likelihood(data.x, data.y, kernel, Modulation::kSmooth, FullScale(20, 12));
  std::mt19937 engine(2);
  std::uniform_real_distribution<double> u(0.1, 0.9);
  Eigen::VectorXd g(120);
  for (int i = 0; i < 120; ++i) g[i] = u(engine);
  LikelihoodEvaluation at;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(g, true, false, &at, &error)) << error;
  const double h = 1e-6;
  for (int k = 0; k < 120; k += 9) {
    Eigen::VectorXd plus = g, minus = g;
    plus[k] += h;
    minus[k] -= h;
    LikelihoodEvaluation ep, em;
    ASSERT_TRUE(likelihood.Evaluate(plus, false, false, &ep, &error));
    ASSERT_TRUE(likelihood.Evaluate(minus, false, false, &em, &error));
    const double numeric = (ep.log_marginal_likelihood - em.log_marginal_likelihood) / (2.0 * h);
    EXPECT_NEAR(at.leverage_gradient[k], numeric, 1e-5 * (1.0 + std::abs(numeric))) << k;
  }
}

// Continuous leverages (both halves of the low rank in one piece) and binary ones (disjoint
// pieces); more test points than one batch, in an order the batches change.
class FullScalePrediction : public ::testing::TestWithParam<bool> {};

TEST_P(FullScalePrediction, MatchesDenseReference) {
  const bool continuous = GetParam();
  const Data data = Field(200, 1, 4);
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.03, 0.01);
  MarginalLikelihood likelihood(data.x, data.y, kernel, Modulation::kSmooth, FullScale(25, 14));
  Eigen::VectorXd g = Eigen::VectorXd::Ones(200);
  for (int i = 0; i < 200; i += 5) g[i] = 0.0;
  if (continuous) g[3] = 0.4;
  LikelihoodEvaluation evaluation;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(g, false, false, &evaluation, &error)) << error;
  const int q = 1100;
  const Data test = Field(q, 1, 77);
  Eigen::MatrixXd mean;
  Eigen::VectorXd variance;
  ASSERT_TRUE(likelihood.FullScalePredict(test.x, &mean, &variance, &error)) << error;
  const Eigen::MatrixXd B = ReferenceCross(likelihood.kernel_matrix(), data.x, data.x);
  const Eigen::MatrixXd cross = ReferenceCross(likelihood.kernel_matrix(), data.x, test.x);
  const Reference r = Dense(B, g, kernel.noise_variance(), data.y);
  const Eigen::VectorXd to_test = (0.5 * M_PI * g).array().sin();  // M(1, g_j)
  const Eigen::MatrixXd k_t = to_test.asDiagonal() * cross;
  const Eigen::MatrixXd expected_mean = k_t.transpose() * r.alpha;
  EXPECT_LT((mean - expected_mean).norm(), 1e-8 * expected_mean.norm());
  const Eigen::MatrixXd solved = r.K.llt().solve(k_t);
  for (int c = 0; c < q; ++c) {
    const double expected = kernel.signal_variance() - k_t.col(c).dot(solved.col(c));
    EXPECT_NEAR(variance[c], std::max(0.0, expected), 1e-8) << c;
  }
  // The local sparse term (for large test sets) never gives less than the exact variance, and
  // stays close to it.
  Eigen::MatrixXd local_mean;
  Eigen::VectorXd local_variance;
  ASSERT_TRUE(likelihood.FullScalePredict(test.x, &local_mean, &local_variance, &error, 0.0));
  EXPECT_EQ(local_mean, mean);
  for (int c = 0; c < q; ++c) {
    EXPECT_GE(local_variance[c], variance[c] - 1e-12) << c;
    EXPECT_LE(local_variance[c], variance[c] + 0.2 * (variance[c] + kernel.noise_variance())) << c;
  }
  // Mean only gives the same mean.
  Eigen::MatrixXd mean_only;
  ASSERT_TRUE(likelihood.FullScalePredict(test.x, &mean_only, nullptr, &error));
  EXPECT_EQ(mean_only, mean);
}

INSTANTIATE_TEST_SUITE_P(Leverages, FullScalePrediction, ::testing::Values(true, false),
                         [](const ::testing::TestParamInfo<bool>& info) {
                           return info.param ? "Continuous" : "Binary";
                         });

TEST(FullScale, RefusesWhatItCannotDo) {
  const Data data = Field(60, 1, 1);
  std::string error;
  LikelihoodEvaluation evaluation;
  // Hyperparameter gradients are not available.
  MarginalLikelihood se(data.x, data.y, Kernel::SquaredExponential(1.0, 0.05, 0.01),
                        Modulation::kSmooth, FullScale(10, 8));
  EXPECT_FALSE(se.Evaluate(Eigen::VectorXd::Ones(60), false, true, &evaluation, &error));
  EXPECT_NE(error.find("hyperparameter gradients"), std::string::npos) << error;
  // The linear modulation does not factor.
  MarginalLikelihood linear(data.x, data.y, Kernel::SquaredExponential(1.0, 0.05, 0.01),
                            Modulation::kLinear, FullScale(10, 8));
  EXPECT_FALSE(linear.Evaluate(Eigen::VectorXd::Ones(60), false, false, &evaluation, &error));
  EXPECT_NE(error.find("smooth modulation"), std::string::npos) << error;
  // A compact kernel is sparse already.
  MarginalLikelihood wendland(data.x, data.y, Kernel::Wendland(1.0, 0.2, 0.01), Modulation::kSmooth,
                              FullScale(10, 8));
  EXPECT_FALSE(wendland.Evaluate(Eigen::VectorXd::Ones(60), false, false, &evaluation, &error));
  EXPECT_NE(error.find("non-compact"), std::string::npos) << error;
}

TEST(FullScale, AutoPicksItAboveTheDenseLimit) {
  const Data data = Field(400, 1, 2);
  LikelihoodOptions options;
  options.full_scale_above = 300;
  EXPECT_EQ(ChooseStorage(data.x, Kernel::SquaredExponential(1.0, 0.05, 0.01), options),
            KernelMatrix::Storage::kFullScale);
  options.full_scale_above = 400;
  EXPECT_EQ(ChooseStorage(data.x, Kernel::SquaredExponential(1.0, 0.05, 0.01), options),
            KernelMatrix::Storage::kDense);
}

}  // namespace
}  // namespace levgp
