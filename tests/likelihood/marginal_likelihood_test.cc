#include "levgp/likelihood/marginal_likelihood.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <random>

#include "support/likelihood_problem.h"
#include "support/random_points.h"

namespace levgp {
namespace {

using testing_support::Problem;
using testing_support::RandomLeverage;
using testing_support::RandomProblem;

struct GradientCase {
  const char* name;
  Kernel kernel;
  Modulation modulation;
  SolverType solver;
  int dim;
  int outputs;
};

Kernel Ard(Kernel k, std::vector<double> s) {
  k.set_input_scales(s);
  return k;
}

class GradientCheck : public ::testing::TestWithParam<GradientCase> {};

// Central differences of L in every leverage and every log hyperparameter against the analytic
// gradient. Leverages are distinct so that the linear modulation's kink is not crossed.
TEST_P(GradientCheck, MatchesFiniteDifferences) {
  const GradientCase& c = GetParam();
  const int n = 25;
  const Problem p = RandomProblem(n, c.dim, c.outputs, 7);
  LikelihoodOptions options;
  options.solver = c.solver;
  MarginalLikelihood likelihood(p.x, p.y, c.kernel, c.modulation, options);
  EXPECT_EQ(likelihood.is_sparse(), c.solver == SolverType::kCholmod);
  const Eigen::VectorXd g = RandomLeverage(n, 3);
  LikelihoodEvaluation at;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(g, true, true, &at, &error)) << error;
  const double h = 1e-6;
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd plus = g, minus = g;
    plus[k] += h;
    minus[k] -= h;
    LikelihoodEvaluation ep, em;
    ASSERT_TRUE(likelihood.Evaluate(plus, false, false, &ep, &error));
    ASSERT_TRUE(likelihood.Evaluate(minus, false, false, &em, &error));
    const double fd = (ep.log_marginal_likelihood - em.log_marginal_likelihood) / (2 * h);
    EXPECT_NEAR(at.leverage_gradient[k], fd, 1e-5 * (1.0 + std::abs(fd))) << c.name << " g" << k;
  }
  const Eigen::VectorXd theta = c.kernel.LogHyperparameters();
  for (int t = 0; t < theta.size(); ++t) {
    Kernel kp = c.kernel, km = c.kernel;
    Eigen::VectorXd tp = theta, tm = theta;
    tp[t] += h;
    tm[t] -= h;
    kp.SetLogHyperparameters(tp);
    km.SetLogHyperparameters(tm);
    LikelihoodEvaluation ep, em;
    likelihood.SetKernel(kp);
    ASSERT_TRUE(likelihood.Evaluate(g, false, false, &ep, &error));
    likelihood.SetKernel(km);
    ASSERT_TRUE(likelihood.Evaluate(g, false, false, &em, &error));
    const double fd = (ep.log_marginal_likelihood - em.log_marginal_likelihood) / (2 * h);
    EXPECT_NEAR(at.log_hyper_gradient[t], fd, 1e-5 * (1.0 + std::abs(fd)))
        << c.name << " " << c.kernel.HyperparameterNames()[t];
  }
}

INSTANTIATE_TEST_SUITE_P(
    KernelsModulationsSolvers, GradientCheck,
    ::testing::Values(
        GradientCase{"se_smooth", Kernel::SquaredExponential(1.2, 0.08, 0.05), Modulation::kSmooth,
                     SolverType::kDense, 2, 1},
        GradientCase{"se_linear", Kernel::SquaredExponential(0.8, 0.05, 0.1), Modulation::kLinear,
                     SolverType::kDense, 2, 1},
        GradientCase{"se_smooth_two_outputs", Kernel::SquaredExponential(1.0, 0.1, 0.05),
                     Modulation::kSmooth, SolverType::kDense, 1, 2},
        GradientCase{"se_ard", Ard(Kernel::SquaredExponential(1.0, 0.1, 0.05), {0.7, 1.4}),
                     Modulation::kSmooth, SolverType::kDense, 2, 1},
        GradientCase{"matern12_smooth", Kernel::Matern(1.1, 0.06, 0.05, 0), Modulation::kSmooth,
                     SolverType::kDense, 2, 1},
        GradientCase{"matern52_ard", Ard(Kernel::Matern(0.9, 0.1, 0.05, 2), {0.8, 1.3}),
                     Modulation::kSmooth, SolverType::kDense, 2, 1},
        GradientCase{"wendland_smooth_dense", Kernel::Wendland(1.0, 0.5, 0.05), Modulation::kSmooth,
                     SolverType::kDense, 2, 1},
        GradientCase{"wendland_linear_dense", Kernel::Wendland(1.5, 0.6, 0.05), Modulation::kLinear,
                     SolverType::kDense, 3, 1},
        GradientCase{"wendland_smooth_cholmod", Kernel::Wendland(1.0, 0.45, 0.05),
                     Modulation::kSmooth, SolverType::kCholmod, 2, 2},
        GradientCase{"wendland_linear_cholmod", Kernel::Wendland(1.0, 0.5, 0.05, 2),
                     Modulation::kLinear, SolverType::kCholmod, 2, 1},
        GradientCase{"wendland_ard_cholmod", Ard(Kernel::Wendland(1.0, 0.5, 0.05), {0.9, 1.2}),
                     Modulation::kSmooth, SolverType::kCholmod, 2, 1}),
    [](const ::testing::TestParamInfo<GradientCase>& info) {
      return std::string(info.param.name);
    });

TEST(MarginalLikelihood, AllLeveragesOneIsThePlainGaussianProcess) {
  const Problem p = RandomProblem(30, 2, 1, 1);
  const Kernel kernel = Kernel::SquaredExponential(1.1, 0.07, 0.04);
  MarginalLikelihood likelihood(p.x, p.y, kernel, Modulation::kSmooth);
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(30), false, false, &e, &error));
  Eigen::MatrixXd K(30, 30);
  for (int i = 0; i < 30; ++i)
    for (int j = 0; j < 30; ++j)
      K(i, j) = 1.1 * std::exp(-0.5 * (p.x.row(i) - p.x.row(j)).squaredNorm() / 0.07) +
                (i == j ? 0.04 : 0.0);
  Eigen::LLT<Eigen::MatrixXd> llt(K);
  const double expected = -0.5 * p.y.col(0).dot(llt.solve(p.y.col(0))) -
                          llt.matrixLLT().diagonal().array().log().sum() -
                          15.0 * std::log(2 * M_PI);
  EXPECT_NEAR(e.log_marginal_likelihood, expected, 1e-10 * std::abs(expected));
}

// With the smooth modulation, dM/dg vanishes where leverages are equal: g = 1 is stationary.
TEST(MarginalLikelihood, AllOnesIsStationaryForTheSmoothModulation) {
  const Problem p = RandomProblem(20, 2, 1, 2);
  MarginalLikelihood likelihood(p.x, p.y, Kernel::SquaredExponential(1.0, 0.1, 0.05),
                                Modulation::kSmooth);
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(20), true, false, &e, &error));
  EXPECT_LT(e.leverage_gradient.lpNorm<Eigen::Infinity>(), 1e-12);
}

TEST(MarginalLikelihood, SparseAgreesWithDenseToHighAccuracy) {
  const int n = 300;
  const Problem p = RandomProblem(n, 2, 2, 9);
  const Kernel kernel = Kernel::Wendland(1.3, 0.15, 0.02);
  LikelihoodOptions dense_options, sparse_options;
  dense_options.solver = SolverType::kDense;
  sparse_options.solver = SolverType::kCholmod;
  MarginalLikelihood dense(p.x, p.y, kernel, Modulation::kSmooth, dense_options);
  MarginalLikelihood sparse(p.x, p.y, kernel, Modulation::kSmooth, sparse_options);
  ASSERT_TRUE(sparse.is_sparse());
  const Eigen::VectorXd g = RandomLeverage(n, 4);
  LikelihoodEvaluation a, b;
  std::string error;
  ASSERT_TRUE(dense.Evaluate(g, true, true, &a, &error)) << error;
  ASSERT_TRUE(sparse.Evaluate(g, true, true, &b, &error)) << error;
  EXPECT_NEAR(a.log_marginal_likelihood, b.log_marginal_likelihood,
              1e-10 * std::abs(a.log_marginal_likelihood));
  EXPECT_LT((a.leverage_gradient - b.leverage_gradient).norm(), 1e-8 * a.leverage_gradient.norm());
  EXPECT_LT((a.log_hyper_gradient - b.log_hyper_gradient).norm(),
            1e-8 * a.log_hyper_gradient.norm());
}

TEST(MarginalLikelihood, KeepsTheAnalysisWhileTheSupportIsUnchanged) {
  const Problem p = RandomProblem(200, 2, 1, 5);
  LikelihoodOptions options;
  options.solver = SolverType::kCholmod;
  Kernel kernel = Kernel::Wendland(1.0, 0.2, 0.05);
  MarginalLikelihood likelihood(p.x, p.y, kernel, Modulation::kSmooth, options);
  LikelihoodEvaluation e;
  std::string error;
  for (int k = 0; k < 3; ++k)
    ASSERT_TRUE(likelihood.Evaluate(RandomLeverage(200, k), true, false, &e, &error));
  kernel.set_signal_variance(2.0);
  kernel.set_noise_variance(0.1);
  likelihood.SetKernel(kernel);
  ASSERT_TRUE(likelihood.Evaluate(RandomLeverage(200, 9), true, true, &e, &error));
  EXPECT_EQ(likelihood.factorization_stats().analyses, 1);
  kernel.set_support_radius(0.3);
  likelihood.SetKernel(kernel);
  ASSERT_TRUE(likelihood.Evaluate(RandomLeverage(200, 9), false, false, &e, &error));
  EXPECT_EQ(likelihood.factorization_stats().analyses, 2);
}

// The stochastic gradient is unbiased: its mean over many seeds lies within 3 standard errors of
// the exact value, entry by entry (a few entries may fall outside by chance; we allow 1%).
TEST(MarginalLikelihood, StochasticGradientIsUnbiased) {
  const int n = 150;
  const Problem p = RandomProblem(n, 2, 1, 12);
  const Kernel kernel = Kernel::Wendland(1.0, 0.2, 0.05);
  LikelihoodOptions exact_options;
  exact_options.solver = SolverType::kCholmod;
  MarginalLikelihood exact(p.x, p.y, kernel, Modulation::kSmooth, exact_options);
  const Eigen::VectorXd g = RandomLeverage(n, 6);
  LikelihoodEvaluation reference;
  std::string error;
  ASSERT_TRUE(exact.Evaluate(g, true, true, &reference, &error));
  const int seeds = 40;
  Eigen::MatrixXd lev(n, seeds), hyp(reference.log_hyper_gradient.size(), seeds);
  double mean_reported_stderr = 0.0;
  for (int s = 0; s < seeds; ++s) {
    LikelihoodOptions options = exact_options;
    options.gradient = GradientMethod::kStochastic;
    options.probes = 16;
    options.seed = 100 + s;
    MarginalLikelihood stochastic(p.x, p.y, kernel, Modulation::kSmooth, options);
    LikelihoodEvaluation e;
    ASSERT_TRUE(stochastic.Evaluate(g, true, true, &e, &error));
    EXPECT_NEAR(e.log_marginal_likelihood, reference.log_marginal_likelihood, 1e-9);
    lev.col(s) = e.leverage_gradient;
    hyp.col(s) = e.log_hyper_gradient;
    mean_reported_stderr += e.leverage_gradient_stderr.mean() / seeds;
  }
  auto outside = [seeds](const Eigen::MatrixXd& samples, const Eigen::VectorXd& truth) {
    const Eigen::VectorXd mean = samples.rowwise().mean();
    const Eigen::VectorXd sd =
        ((samples.colwise() - mean).array().square().rowwise().sum() / (seeds - 1)).sqrt();
    int count = 0;
    for (int i = 0; i < truth.size(); ++i)
      count += std::abs(mean[i] - truth[i]) > 3.0 * sd[i] / std::sqrt(seeds) + 1e-12;
    return count;
  };
  EXPECT_LE(outside(lev, reference.leverage_gradient), 3);
  EXPECT_EQ(outside(hyp, reference.log_hyper_gradient), 0);
  // The reported standard error describes the spread between seeds.
  const Eigen::VectorXd mean = lev.rowwise().mean();
  const double spread =
      std::sqrt((lev.colwise() - mean).array().square().sum() / ((seeds - 1.0) * n));
  EXPECT_NEAR(mean_reported_stderr, spread, 0.35 * spread);
}

TEST(MarginalLikelihood, DuplicateInputsWorkBecauseNoiseSitsOnTheDiagonal) {
  Eigen::MatrixXd x(4, 1);
  x << 0.1, 0.1, 0.1, 0.5;
  Eigen::MatrixXd y(4, 1);
  y << 1.0, 1.2, 0.9, -0.3;
  MarginalLikelihood likelihood(x, y, Kernel::SquaredExponential(1.0, 0.1, 0.01),
                                Modulation::kSmooth);
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(4), true, true, &e, &error)) << error;
  EXPECT_EQ(e.jitter, 0.0);
  EXPECT_TRUE(std::isfinite(e.log_marginal_likelihood));
}

// The sparse path's local predictive against a direct computation from the kernel over all pairs:
// for a sample k, the neighbours within the support that lie in the asked block, their weighted
// sum and c^T (B_NN + w2 I)^-1 c by a dense solve.
TEST(MarginalLikelihood, ConditionOnNeighboursIsTheLocalPredictive) {
  const int n = 1600;
  const Eigen::MatrixXd x = testing_support::RandomPoints(n, 2, 61);
  const Eigen::MatrixXd y = (5.0 * x.col(0)).array().sin().matrix();
  Eigen::MatrixXd weights = testing_support::RandomPoints(n, 2, 62);
  weights.col(0).array() -= 0.5;
  std::mt19937 rng(63);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const Kernel kernel = Kernel::Wendland(1.3, 0.08, 0.02, 1);
  LikelihoodOptions options;
  options.solver = SolverType::kCholmod;
  MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth, options);
  ASSERT_TRUE(likelihood.is_sparse());
  const RowMajorMatrix points = x;  // one point contiguous, as Kernel::Evaluate reads it
  NeighbourQuery query;
  query.block.resize(n);
  query.target.resize(n);
  for (int i = 0; i < n; ++i) {
    query.block[i] = uniform(rng) < 0.3 ? 0 : 1;
    query.target[i] = i % 5 == 0 ? -1 : static_cast<signed char>(i % 2);
  }
  query.weights = weights;
  query.want_explained = true;
  const std::vector<signed char>& block = query.block;
  const std::vector<signed char>& target = query.target;
  NeighbourConditionals result;
  ASSERT_TRUE(likelihood.ConditionOnNeighbours(query, &result));
  int checked = 0, empty = 0;
  for (int k = 0; k < n; k += 7) {
    if (target[k] < 0) {
      EXPECT_EQ(result.prior[k], 0.0);
      EXPECT_EQ(result.mean.row(k).norm(), 0.0);
      continue;
    }
    std::vector<int> members;
    for (int j = 0; j < n; ++j) {
      if (j != k && block[j] == target[k] && (x.row(j) - x.row(k)).norm() < 0.08)
        members.push_back(j);
    }
    const int s = static_cast<int>(members.size());
    Eigen::MatrixXd local(s, s);
    Eigen::VectorXd c(s);
    Eigen::RowVectorXd mean = Eigen::RowVectorXd::Zero(2);
    for (int p = 0; p < s; ++p) {
      c[p] = kernel.Evaluate(points.row(k).data(), points.row(members[p]).data(), 2);
      mean += c[p] * weights.row(members[p]);
      for (int q = 0; q < s; ++q) {
        local(p, q) =
            kernel.Evaluate(points.row(members[p]).data(), points.row(members[q]).data(), 2);
      }
      local(p, p) += kernel.noise_variance();
    }
    const double explained = s == 0 ? 0.0 : c.dot(local.ldlt().solve(c));
    if (s == 0) ++empty;
    EXPECT_NEAR(result.prior[k], 1.3, 1e-12);
    EXPECT_NEAR(result.explained[k], explained, 1e-10 * (1.0 + explained)) << k;
    EXPECT_LT((result.mean.row(k) - mean).norm(), 1e-12 * (1.0 + mean.norm())) << k;
    EXPECT_GT(result.explained[k], -1e-15);
    EXPECT_LT(result.explained[k], 1.3);
    ++checked;
  }
  EXPECT_GT(checked, 150);
  EXPECT_LT(empty, checked / 4);
  // Leave the 3 nearest out and krige from the next 5 (ties cannot occur with random points).
  query.leave_out = 3;
  query.max_given = 5;
  ASSERT_TRUE(likelihood.ConditionOnNeighbours(query, &result));
  int kriged = 0, too_few = 0;
  for (int k = 1; k < n; k += 7) {
    if (target[k] < 0) continue;
    std::vector<std::pair<double, int>> candidates;
    for (int j = 0; j < n; ++j) {
      if (j != k && block[j] == target[k] && (x.row(j) - x.row(k)).norm() < 0.08)
        candidates.emplace_back(kernel.Evaluate(points.row(k).data(), points.row(j).data(), 2), j);
    }
    if (candidates.size() < 6) {
      EXPECT_TRUE(std::isnan(result.mean(k, 0))) << k;
      ++too_few;
      continue;
    }
    std::sort(candidates.begin(), candidates.end(),
              [](const auto& a, const auto& b) { return a.first > b.first; });
    const int s = std::min<int>(5, static_cast<int>(candidates.size()) - 3);
    Eigen::MatrixXd local(s, s), values(s, 2);
    Eigen::VectorXd c(s);
    for (int p = 0; p < s; ++p) {
      const int j = candidates[3 + p].second;
      c[p] = candidates[3 + p].first;
      values.row(p) = weights.row(j);
      for (int q = 0; q < s; ++q) {
        local(p, q) =
            kernel.Evaluate(points.row(j).data(), points.row(candidates[3 + q].second).data(), 2);
      }
      local(p, p) += kernel.noise_variance();
    }
    const Eigen::VectorXd solved = local.ldlt().solve(c);
    const Eigen::RowVectorXd mean = solved.transpose() * values;
    EXPECT_NEAR(result.explained[k], c.dot(solved), 1e-10) << k;
    EXPECT_LT((result.mean.row(k) - mean).norm(), 1e-10 * (1.0 + mean.norm())) << k;
    ++kriged;
  }
  EXPECT_GT(kriged, 100);
  EXPECT_LT(too_few, kriged / 4);
  // Off the sparse path there is no pattern to condition on.
  options.solver = SolverType::kDense;
  MarginalLikelihood dense(x.topRows(200), y.topRows(200), kernel, Modulation::kSmooth, options);
  NeighbourQuery small;
  small.block.assign(200, 1);
  small.target.assign(200, 1);
  small.weights = weights.topRows(200);
  EXPECT_FALSE(dense.ConditionOnNeighbours(small, &result));
}

}  // namespace
}  // namespace levgp
