// MUMPS against CHOLMOD, run under `mpirun -np 2` (tests/CMakeLists.txt): rank 0 runs the tests,
// rank 1 serves its MUMPS steps, so every factorisation here is distributed over two ranks.
#include "levgp/linalg/mumps_cholesky.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/probed_diagonal.h"
#include "levgp/linalg/cholmod_cholesky.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/optim/binary_leverage_search.h"
#include "likelihood/rank_passes/rank_passes.h"
#include "support/kernel_lower.h"
#include "support/random_points.h"

namespace levgp {
namespace {

int g_ranks = 1;

using testing_support::RandomPoints;

// A smooth field with every seventh reading replaced by an outlier.
Eigen::MatrixXd Field(const Eigen::MatrixXd& x, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.05);
  Eigen::MatrixXd y(x.rows(), 1);
  for (int i = 0; i < x.rows(); ++i) {
    y(i, 0) = std::sin(6.0 * x(i, 0)) * std::cos(4.0 * x(i, 1)) + noise(rng);
    if (i % 7 == 3) y(i, 0) += 2.5;
  }
  return y;
}

using testing_support::KernelLower;

double RelativeDifference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).lpNorm<Eigen::Infinity>() / b.lpNorm<Eigen::Infinity>();
}

TEST(MumpsCholeskyTest, RunsOnTwoRanks) {
  // The whole point of this executable: a one-rank run would not exercise the distributed input.
  EXPECT_EQ(g_ranks, 2);
  MumpsCholesky mumps;
  EXPECT_EQ(mumps.ranks(), g_ranks);
}

TEST(MumpsCholeskyTest, MatchesCholmodAndKeepsTheAnalysis) {
  const Eigen::MatrixXd points = RandomPoints(400, 2, 3);
  Kernel kernel = Kernel::Wendland(1.0, 0.12, 0.05);
  const SparseMatrix lower = KernelLower(points, kernel);
  MumpsCholesky mumps;
  CholmodCholesky cholmod;
  std::string error;
  ASSERT_TRUE(mumps.AnalysePattern(lower, &error)) << error;
  ASSERT_TRUE(cholmod.AnalysePattern(lower, &error)) << error;
  std::mt19937 rng(5);
  std::normal_distribution<double> normal;
  Eigen::MatrixXd rhs(lower.rows(), 37);  // many right-hand sides in one solve
  for (Eigen::Index k = 0; k < rhs.size(); ++k) rhs.data()[k] = normal(rng);
  for (double scale : {1.0, 1.7}) {  // a refactorisation with new values on the same pattern
    SparseMatrix values = lower * scale;
    ASSERT_TRUE(mumps.Factorize(values, &error)) << error;
    ASSERT_TRUE(cholmod.Factorize(values, &error)) << error;
    EXPECT_NEAR(mumps.LogDeterminant(), cholmod.LogDeterminant(),
                1e-12 * std::abs(cholmod.LogDeterminant()));
    const Eigen::MatrixXd x = mumps.Solve(rhs), reference = cholmod.Solve(rhs);
    EXPECT_LT((x - reference).norm() / reference.norm(), 1e-12);
    const SparseMatrix inverse = mumps.SparseInverseSubset();
    const SparseMatrix reference_inverse = cholmod.SparseInverseSubset();
    ASSERT_EQ(inverse.nonZeros(), reference_inverse.nonZeros());
    const Eigen::Map<const Eigen::VectorXd> a(inverse.valuePtr(), inverse.nonZeros());
    const Eigen::Map<const Eigen::VectorXd> b(reference_inverse.valuePtr(),
                                              reference_inverse.nonZeros());
    EXPECT_LT(RelativeDifference(a, b), 1e-12);
    EXPECT_LT(RelativeDifference(mumps.InverseDiagonal(), reference_inverse.diagonal()), 1e-12);
  }
  EXPECT_EQ(mumps.stats().analyses, 1);
  EXPECT_EQ(mumps.stats().factorizations, 2);
  EXPECT_GT(mumps.stats().nnz_factor, lower.nonZeros());
}

TEST(MumpsCholeskyTest, NotPositiveDefiniteIsAClearError) {
  const Eigen::MatrixXd points = RandomPoints(200, 2, 4);
  SparseMatrix lower = KernelLower(points, Kernel::Wendland(1.0, 0.15, 0.05));
  for (int j = 0; j < 200; j += 50) lower.coeffRef(j, j) = -1.0;
  MumpsCholesky mumps;
  std::string error;
  ASSERT_TRUE(mumps.AnalysePattern(lower, &error)) << error;
  EXPECT_FALSE(mumps.Factorize(lower, &error));
  EXPECT_NE(error.find("not positive definite"), std::string::npos) << error;
  EXPECT_NE(error.find("INFOG(1)"), std::string::npos) << error;
  // The instance stays usable: the jitter retry of FactorizeWithJitter refactorises it.
  for (int j = 0; j < 200; j += 50) lower.coeffRef(j, j) = 1.05;
  EXPECT_TRUE(mumps.Factorize(lower, &error)) << error;
  // A pattern other than the analysed one is refused before MUMPS sees it.
  SparseMatrix other = KernelLower(points, Kernel::Wendland(1.0, 0.2, 0.05));
  EXPECT_FALSE(mumps.Factorize(other, &error));
  EXPECT_NE(error.find("pattern differs"), std::string::npos) << error;
}

struct Evaluated {
  LikelihoodEvaluation evaluation;
  std::string solver;
};

Evaluated Evaluate(SolverType solver, GradientMethod gradient, Modulation modulation) {
  const Eigen::MatrixXd x = RandomPoints(500, 2, 7);
  const Eigen::MatrixXd y = Field(x, 8);
  LikelihoodOptions options;
  options.solver = solver;
  options.mumps_min_samples = 0;
  options.gradient = gradient;
  options.probes = 16;
  options.seed = 11;
  MarginalLikelihood likelihood(x, y, Kernel::Wendland(1.0, 0.11, 0.05), modulation, options);
  Eigen::VectorXd leverage(x.rows());
  for (int i = 0; i < x.rows(); ++i) leverage[i] = i % 7 == 3 ? 0.2 : 0.9 + 0.1 * std::sin(i);
  Evaluated out;
  std::string error;
  EXPECT_TRUE(likelihood.Evaluate(leverage, true, true, &out.evaluation, &error)) << error;
  out.solver = likelihood.solver_name();
  return out;
}

class MumpsLikelihoodTest
    : public ::testing::TestWithParam<std::tuple<GradientMethod, Modulation>> {};

TEST_P(MumpsLikelihoodTest, EqualsCholmod) {
  const auto [gradient, modulation] = GetParam();
  const Evaluated mumps = Evaluate(SolverType::kMumps, gradient, modulation);
  const Evaluated cholmod = Evaluate(SolverType::kCholmod, gradient, modulation);
  EXPECT_EQ(mumps.solver, "mumps");
  EXPECT_EQ(cholmod.solver, "cholmod");
  const LikelihoodEvaluation& a = mumps.evaluation;
  const LikelihoodEvaluation& b = cholmod.evaluation;
  EXPECT_NEAR(a.log_marginal_likelihood, b.log_marginal_likelihood,
              1e-10 * std::abs(b.log_marginal_likelihood));
  ASSERT_EQ(a.leverage_gradient.size(), b.leverage_gradient.size());
  EXPECT_LT(RelativeDifference(a.leverage_gradient, b.leverage_gradient), 1e-10);
  EXPECT_LT(RelativeDifference(a.log_hyper_gradient, b.log_hyper_gradient), 1e-10);
  if (gradient == GradientMethod::kStochastic) {
    // Same seed, same probes: the standard errors agree as well.
    EXPECT_LT(RelativeDifference(a.leverage_gradient_stderr, b.leverage_gradient_stderr), 1e-10);
  }
}

INSTANTIATE_TEST_SUITE_P(
    GradientsAndModulations, MumpsLikelihoodTest,
    ::testing::Combine(::testing::Values(GradientMethod::kExact, GradientMethod::kStochastic),
                       ::testing::Values(Modulation::kSmooth, Modulation::kLinear)));

// The stochastic gradient computed where K lives (each rank its own rows' entries, its own rows of
// the probes) equals the one-process estimate from the same probes: values and standard errors,
// leverage and hyperparameters (ARD scales, two outputs), both modulations, over evaluations that
// draw fresh probes; and rank 0 never builds B.
TEST(MumpsLikelihoodTest, StochasticGradientOnTheRanksEqualsOneProcess) {
  const Eigen::MatrixXd x = RandomPoints(800, 2, 53);
  Eigen::MatrixXd y(x.rows(), 2);
  y.col(0) = Field(x, 54).col(0);
  y.col(1) = Field(x, 55).col(0) * 0.5;
  Kernel kernel = Kernel::Wendland(1.0, 0.1, 0.05, 1);
  kernel.set_input_scales({1.0, 1.4});
  for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
    LikelihoodOptions options;
    options.mumps_min_samples = 0;
    options.gradient = GradientMethod::kStochastic;
    options.probes = 12;
    options.seed = 57;
    options.solver = SolverType::kMumps;
    MarginalLikelihood on_ranks(x, y, kernel, modulation, options);
    options.solver = SolverType::kCholmod;
    MarginalLikelihood here(x, y, kernel, modulation, options);
    for (int evaluation = 0; evaluation < 2; ++evaluation) {
      Eigen::VectorXd leverage(x.rows());
      for (int i = 0; i < x.rows(); ++i)
        leverage[i] = i % 9 == evaluation ? 0.1 : 0.8 + 0.2 * std::cos(i + evaluation);
      LikelihoodEvaluation a, b;
      std::string error;
      ASSERT_TRUE(on_ranks.Evaluate(leverage, true, true, &a, &error)) << error;
      ASSERT_TRUE(here.Evaluate(leverage, true, true, &b, &error)) << error;
      EXPECT_STREQ(on_ranks.solver_name(), "mumps");
      EXPECT_NEAR(a.log_marginal_likelihood, b.log_marginal_likelihood,
                  1e-10 * std::abs(b.log_marginal_likelihood));
      EXPECT_LT(RelativeDifference(a.leverage_gradient, b.leverage_gradient), 1e-10);
      EXPECT_LT(RelativeDifference(a.leverage_gradient_stderr, b.leverage_gradient_stderr), 1e-10);
      ASSERT_EQ(a.log_hyper_gradient.size(), kernel.NumHyperparameters());
      EXPECT_LT(RelativeDifference(a.log_hyper_gradient, b.log_hyper_gradient), 1e-10);
      EXPECT_LT(RelativeDifference(a.log_hyper_gradient_stderr, b.log_hyper_gradient_stderr),
                1e-10);
      EXPECT_GT(a.leverage_gradient_stderr.minCoeff(), 0.0);
      // The leverage gradient alone, as PLM asks for it (each evaluation draws its probes, so
      // both sides count it).
      LikelihoodEvaluation c, d;
      ASSERT_TRUE(on_ranks.Evaluate(leverage, true, false, &c, &error)) << error;
      ASSERT_TRUE(here.Evaluate(leverage, true, false, &d, &error)) << error;
      EXPECT_EQ(c.log_hyper_gradient.size(), 0);
      EXPECT_LT(RelativeDifference(c.leverage_gradient, d.leverage_gradient), 1e-10);
      // Fresh probes: a new estimate of the same gradient.
      EXPECT_GT(RelativeDifference(c.leverage_gradient, a.leverage_gradient), 1e-6);
    }
    EXPECT_FALSE(on_ranks.kernel_matrix().sparse_base_built());
  }
}

// The mean of the stochastic leverage gradient over independent probe sets is the exact gradient,
// and the standard error it reports is the spread it shows: E z^2 = 1 for
// z = (mean - exact) / (stderr / sqrt(evaluations)), pooled over the 500 entries.
TEST(MumpsLikelihoodTest, StochasticGradientIsUnbiasedWithTheStandardErrorItReports) {
  const Eigen::MatrixXd x = RandomPoints(500, 2, 7);
  const Eigen::MatrixXd y = Field(x, 8);
  Eigen::VectorXd leverage(x.rows());
  for (int i = 0; i < x.rows(); ++i) leverage[i] = i % 7 == 3 ? 0.2 : 0.9 + 0.1 * std::sin(i);
  LikelihoodOptions options;
  options.solver = SolverType::kMumps;
  options.mumps_min_samples = 0;
  options.gradient = GradientMethod::kStochastic;
  options.probes = 8;
  MarginalLikelihood stochastic(x, y, Kernel::Wendland(1.0, 0.11, 0.05), Modulation::kSmooth,
                                options);
  options.gradient = GradientMethod::kExact;
  MarginalLikelihood exact(x, y, Kernel::Wendland(1.0, 0.11, 0.05), Modulation::kSmooth, options);
  LikelihoodEvaluation reference, evaluation;
  std::string error;
  ASSERT_TRUE(exact.Evaluate(leverage, true, false, &reference, &error)) << error;
  const int evaluations = 30;  // each draws fresh probes (seed, evaluation count)
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(x.rows()), variance = mean;
  for (int e = 0; e < evaluations; ++e) {
    ASSERT_TRUE(stochastic.Evaluate(leverage, true, false, &evaluation, &error)) << error;
    mean += evaluation.leverage_gradient / evaluations;
    variance += evaluation.leverage_gradient_stderr.array().square().matrix() / evaluations;
  }
  EXPECT_STREQ(stochastic.solver_name(), "mumps");
  const Eigen::ArrayXd z =
      (mean - reference.leverage_gradient).array() / (variance.array() / evaluations).sqrt();
  const double mean_square = z.square().mean();
  EXPECT_GT(mean_square, 0.7) << "the reported standard error is too large";
  EXPECT_LT(mean_square, 1.4) << "biased, or the reported standard error is too small";
  // A biased estimator fails the same check: the exact gradient shifted by one standard error.
  const Eigen::ArrayXd shifted = z + 1.0;
  EXPECT_GT(shifted.square().mean(), 1.7);
}

// K assembled on the ranks from the points gives what K assembled on rank 0 and sent gives: the
// same log determinant and solves for both modulations, with and without a jitter, through a new
// kernel on the same pattern, with ARD input scales. The rows come in random spatial order, and the
// two ranks' blocks are spatially coherent anyway: the halo is a thin strip.
TEST(MumpsCholeskyTest, AssemblyOnTheRanksEqualsSendingK) {
  const Eigen::MatrixXd points = RandomPoints(3000, 2, 29);
  const int n = static_cast<int>(points.rows());
  Kernel kernel = Kernel::Wendland(1.0, 0.06, 0.03, 2);
  kernel.set_input_scales({1.0, 1.3});
  KernelMatrix matrix(points, KernelMatrix::Storage::kSparse);
  matrix.SetKernel(kernel);
  std::mt19937 rng(30);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::VectorXd leverage(n);
  for (int i = 0; i < n; ++i) leverage[i] = uniform(rng);
  Eigen::MatrixXd rhs(n, 3);
  for (Eigen::Index k = 0; k < rhs.size(); ++k) rhs.data()[k] = uniform(rng) - 0.5;
  MumpsCholesky on_ranks, sent;
  std::string error;
  ASSERT_TRUE(on_ranks.AnalyseKernel(kernel, points, &error)) << error;
  ASSERT_TRUE(sent.AnalysePattern(matrix.sparse_base(), &error)) << error;
  if (g_ranks > 1) {
    EXPECT_GT(on_ranks.halo_points(), 0);
  }
  // Both sides of every cut (whole neighbour lists); more cuts with more ranks.
  EXPECT_LT(on_ranks.halo_points(), g_ranks * n / 10);
  EXPECT_FALSE(on_ranks.Factorize(matrix.sparse_base(), &error));
  for (double signal_variance : {1.0, 1.6}) {
    kernel = Kernel::Wendland(signal_variance, 0.06, 0.03, 2);
    kernel.set_input_scales({1.0, 1.3});
    matrix.SetKernel(kernel);
    for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
      for (double added : {0.0, 1e-3}) {
        SparseMatrix K;
        matrix.AssembleSparse(modulation, leverage, &K);
        for (int j = 0; j < n; ++j) K.coeffRef(j, j) += added;
        ASSERT_TRUE(on_ranks.FactorizeKernel(kernel, modulation, leverage, added, &error)) << error;
        ASSERT_TRUE(sent.Factorize(K, &error)) << error;
        EXPECT_NEAR(on_ranks.LogDeterminant(), sent.LogDeterminant(),
                    1e-12 * std::abs(sent.LogDeterminant()));
        const Eigen::MatrixXd x = on_ranks.Solve(rhs), reference = sent.Solve(rhs);
        EXPECT_LT((x - reference).norm() / reference.norm(), 1e-12);
      }
    }
  }
  EXPECT_EQ(on_ranks.stats().analyses, 1);
  // The ranks found the pattern themselves: gathered, it is KernelMatrix's, entry for entry, and
  // MUMPS's entries of the inverse on it are those of the matrix sent from here.
  const SparseMatrix gathered = on_ranks.SparseInverseSubset();
  const SparseMatrix& pattern = matrix.sparse_base();
  ASSERT_EQ(gathered.nonZeros(), pattern.nonZeros());
  EXPECT_TRUE(std::equal(pattern.outerIndexPtr(), pattern.outerIndexPtr() + n + 1,
                         gathered.outerIndexPtr()));
  EXPECT_TRUE(std::equal(pattern.innerIndexPtr(), pattern.innerIndexPtr() + pattern.nonZeros(),
                         gathered.innerIndexPtr()));
  const SparseMatrix inverse = sent.SparseInverseSubset();
  EXPECT_LT(SparseMatrix(gathered - inverse).norm(), 1e-10 * inverse.norm());
}

// The partition the ranks compute between them: each rank holds about n / ranks rows, on random
// points with ARD scales, on a grid whose lines share coordinates (ties go by sample id) and in
// 3-D; every halo is exactly the points of other blocks that K couples to the block (from
// KernelMatrix's pattern); and fewer samples than ranks (ranks with no rows) still factorise as
// CHOLMOD does.
TEST(MumpsCholeskyTest, RanksCutSpaceIntoBalancedBlocksWithExactHalos) {
  Eigen::MatrixXd grid(60 * 50, 2);
  for (int a = 0; a < 60; ++a)
    for (int b = 0; b < 50; ++b) grid.row(50 * a + b) << a / 60.0, b / 50.0;
  struct Case {
    Eigen::MatrixXd points;
    double radius;
    std::vector<double> scales;
  };
  const std::vector<Case> cases = {{RandomPoints(4000, 2, 41), 0.06, {1.0, 1.3}},
                                   {grid, 0.07, {}},
                                   {RandomPoints(3000, 3, 43), 0.12, {}}};
  std::string error;
  for (const Case& c : cases) {
    const int n = static_cast<int>(c.points.rows());
    Kernel kernel = Kernel::Wendland(1.0, c.radius, 0.01, 2);
    if (!c.scales.empty()) kernel.set_input_scales(c.scales);
    MumpsCholesky mumps;
    ASSERT_TRUE(mumps.AnalyseKernel(kernel, c.points, &error)) << error;
    const std::vector<int> owner = mumps.row_ranks();
    ASSERT_EQ(static_cast<int>(owner.size()), n);
    std::vector<int> rows(g_ranks, 0);
    for (int r : owner) {
      ASSERT_GE(r, 0);
      ASSERT_LT(r, g_ranks);
      ++rows[r];
    }
    for (int r = 0; r < g_ranks; ++r) {
      EXPECT_NEAR(rows[r], static_cast<double>(n) / g_ranks, 0.02 * n / g_ranks + 1.0)
          << "rank " << r << " of " << g_ranks;
    }
    KernelMatrix matrix(c.points, KernelMatrix::Storage::kSparse);
    matrix.SetKernel(kernel);
    const SparseMatrix& pattern = matrix.sparse_base();
    std::set<std::pair<int, int>> halo;  // (rank, sample)
    for (int j = 0; j < n; ++j) {
      for (SparseMatrix::InnerIterator it(pattern, j); it; ++it) {
        const int i = static_cast<int>(it.row());
        if (owner[i] == owner[j]) continue;
        halo.emplace(owner[i], j);
        halo.emplace(owner[j], i);
      }
    }
    EXPECT_EQ(mumps.halo_points(), static_cast<long long>(halo.size()));
    if (g_ranks > 1) {
      EXPECT_GT(mumps.halo_points(), 0);
    }
    // Coherent blocks: the halos are the blocks' rims, not a share of the whole.
    EXPECT_LT(mumps.halo_points(), g_ranks * n / 5);
  }
  for (int n : {1, 2}) {
    const Eigen::MatrixXd points = RandomPoints(n, 2, 47);
    const Kernel kernel = Kernel::Wendland(1.0, 0.5, 0.1, 2);
    MumpsCholesky mumps;
    CholmodCholesky cholmod;
    ASSERT_TRUE(mumps.AnalyseKernel(kernel, points, &error)) << error;
    const Eigen::VectorXd leverage = Eigen::VectorXd::Ones(n);
    ASSERT_TRUE(mumps.FactorizeKernel(kernel, Modulation::kSmooth, leverage, 0.0, &error)) << error;
    const SparseMatrix lower = KernelLower(points, kernel);
    ASSERT_TRUE(cholmod.AnalysePattern(lower, &error)) << error;
    ASSERT_TRUE(cholmod.Factorize(lower, &error)) << error;
    EXPECT_NEAR(mumps.LogDeterminant(), cholmod.LogDeterminant(),
                1e-12 * (1.0 + std::abs(cholmod.LogDeterminant())));
  }
}

// The probes' colouring made on the ranks: on one rank it is ColourByDistance's, colour for
// colour; on any number of ranks no two samples closer than the distance share a colour, it needs
// few more colours than one process, and the probes built from it on the ranks (their colours and
// signs never sent) give the estimate the same colouring and signs sent from here give.
TEST(MumpsCholeskyTest, RanksColourTheirRowsAsOneProcessWould) {
  const Eigen::MatrixXd points = RandomPoints(5000, 2, 61);
  Kernel kernel = Kernel::Wendland(1.0, 0.04, 0.02, 2);
  kernel.set_input_scales({1.0, 1.25});
  const int n = static_cast<int>(points.rows());
  const double distance = 2.5 * kernel.support_radius();
  MumpsCholesky mumps;
  std::string error;
  ASSERT_TRUE(mumps.AnalyseKernel(kernel, points, &error)) << error;
  EXPECT_FALSE(mumps.ColourRows(distance, 3, nullptr, &error));  // not factorised yet
  const Eigen::VectorXd leverage = Eigen::VectorXd::Ones(n);
  ASSERT_TRUE(mumps.FactorizeKernel(kernel, Modulation::kSmooth, leverage, 0.0, &error)) << error;
  int colours = 0;
  ASSERT_TRUE(mumps.ColourRows(distance, 3, &colours, &error)) << error;
  const std::vector<int> colour = mumps.row_colours();
  ASSERT_EQ(static_cast<int>(colour.size()), n);
  const Eigen::MatrixXd scaled = ScaledInputs(points, kernel);
  const DistanceColouring reference = ColourByDistance(scaled, distance);
  if (g_ranks == 1) {
    EXPECT_EQ(colours, reference.colours);
    EXPECT_TRUE(colour == reference.colour);
  }
  EXPECT_LE(colours, reference.colours * 6 / 5) << reference.colours << " on one process";
  const SparseMatrix near = NeighbourPattern(scaled, distance);
  long long clashes = 0;
  for (int j = 0; j < n; ++j) {
    EXPECT_GE(colour[j], 0);
    EXPECT_LT(colour[j], colours);
    for (SparseMatrix::InnerIterator it(near, j); it; ++it)
      if (it.row() != j && colour[it.row()] == colour[j]) ++clashes;
  }
  EXPECT_EQ(clashes, 0);
  ProbingOptions probing;
  probing.seed = 3;
  DistanceColouring gathered;
  gathered.colour = colour;
  gathered.colours = colours;
  const Eigen::VectorXd on_ranks = mumps.ProbeDiagonal({}, 0, Eigen::VectorXd(), 64, {});
  const Eigen::VectorXd sent = ProbedInverseDiagonal(mumps, gathered, probing);
  ASSERT_EQ(on_ranks.size(), n);
  EXPECT_LT(RelativeDifference(on_ranks, sent), 1e-12);
}

// The local predictive computed by each rank on its own rows equals the one computed in one process
// from B (the flip search's and the robust start's sparse passes), in both modes, also after a
// kernel change that keeps the pattern (the ranks must recompute their entries) and for rows not
// asked for.
TEST(MumpsLikelihoodTest, ConditionalsOnTheRanksEqualThoseOfOneProcess) {
  const Eigen::MatrixXd x = RandomPoints(2500, 2, 41);
  const int n = static_cast<int>(x.rows());
  Eigen::MatrixXd y(n, 2);
  y.col(0) = Field(x, 42).col(0);
  y.col(1) = Field(x, 43).col(0);
  std::mt19937 rng(44);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::VectorXd leverage(n);
  NeighbourQuery query;
  query.block.resize(n);
  query.target.resize(n);
  for (int i = 0; i < n; ++i) {
    leverage[i] = uniform(rng) < 0.2 ? 0.0 : 1.0;
    query.block[i] = leverage[i] > 0.5 ? 1 : 0;
    const double u = uniform(rng);
    query.target[i] = u < 0.3 ? -1 : (u < 0.6 ? query.block[i] : 1 - query.block[i]);
  }
  Kernel kernel = Kernel::Wendland(1.0, 0.07, 0.01, 1);
  kernel.set_input_scales({1.0, 1.2});
  LikelihoodOptions options;
  options.mumps_min_samples = 0;
  options.solver = SolverType::kMumps;
  MarginalLikelihood on_ranks(x, y, kernel, Modulation::kSmooth, options);
  options.solver = SolverType::kCholmod;
  MarginalLikelihood here(x, y, kernel, Modulation::kSmooth, options);
  LikelihoodEvaluation unused;
  std::string error;
  ASSERT_TRUE(on_ranks.Evaluate(leverage, false, false, &unused, &error)) << error;
  ASSERT_TRUE(here.Evaluate(leverage, false, false, &unused, &error)) << error;
  ASSERT_STREQ(on_ranks.solver_name(), "mumps");
  query.weights = here.alpha();
  for (double signal_variance : {1.0, 1.7}) {
    Kernel changed = Kernel::Wendland(signal_variance, 0.07, 0.01 * signal_variance, 1);
    changed.set_input_scales({1.0, 1.2});
    ASSERT_TRUE(on_ranks.SetKernel(changed, &error)) << error;
    ASSERT_TRUE(here.SetKernel(changed, &error)) << error;
    for (int leave_out : {0, 3}) {
      SCOPED_TRACE(leave_out);
      query.leave_out = leave_out;
      query.max_given = 8;
      query.want_explained = true;
      NeighbourConditionals a, b, direct;
      // On the ranks for certain: the factorisation itself answers, not a fallback here.
      ASSERT_NE(on_ranks.factorization().distributed(), nullptr);
      ASSERT_TRUE(internal::ConditionOnRanks(*on_ranks.factorization().distributed(), changed,
                                             query, &direct, &error))
          << error;
      ASSERT_TRUE(on_ranks.ConditionOnNeighbours(query, &a));
      ASSERT_TRUE(here.ConditionOnNeighbours(query, &b));
      ASSERT_EQ(a.mean.rows(), n);
      ASSERT_EQ(a.mean.cols(), 2);
      // NaN rows (too few candidates to leave 3 out) must agree too: compare with NaN as a value.
      const auto same = [](const Eigen::MatrixXd& p, const Eigen::MatrixXd& q) {
        return ((p.array() == q.array()) || (p.array().isNaN() && q.array().isNaN())).all();
      };
      EXPECT_TRUE(same(a.mean, b.mean));
      EXPECT_TRUE(same(a.explained, b.explained));
      EXPECT_TRUE(same(direct.explained, b.explained));
      EXPECT_TRUE(same(a.prior, b.prior));
      int asked = 0, finite = 0;
      for (int i = 0; i < n; ++i) {
        if (query.target[i] < 0) {
          EXPECT_EQ(a.prior[i], 0.0);
          continue;
        }
        ++asked;
        EXPECT_NEAR(a.prior[i], signal_variance, 1e-12);
        if (std::isfinite(b.explained[i]) && b.explained[i] > 0.0) ++finite;
      }
      EXPECT_GT(asked, n / 2);
      EXPECT_GT(finite, asked / 2);
    }
    // Without weights or explained variance: the priors alone.
    NeighbourQuery bare = query;
    bare.leave_out = 0;
    bare.want_explained = false;
    bare.weights.resize(n, 0);
    NeighbourConditionals priors, reference;
    ASSERT_TRUE(on_ranks.ConditionOnNeighbours(bare, &priors));
    ASSERT_TRUE(here.ConditionOnNeighbours(bare, &reference));
    EXPECT_EQ(priors.mean.cols(), 0);
    EXPECT_EQ(priors.explained.size(), 0);
    EXPECT_EQ((priors.prior - reference.prior).lpNorm<Eigen::Infinity>(), 0.0);
  }
  // All of it without B in this process: the ranks hold their rows of it.
  EXPECT_FALSE(on_ranks.kernel_matrix().sparse_base_built());
  EXPECT_TRUE(here.kernel_matrix().sparse_base_built());
}

// A flip round scored on the ranks, from the outputs, alpha and diag(K^-1) each rank keeps of its
// own rows, equals the one scored in one process: the same samples and gains, with diag(K^-1)
// exact (sent from rank 0) or probed on the ranks; alpha stays on the ranks until asked for, and
// rank 0 never builds B. With probing, the reference is rank 0's own probe of the same
// factorisation (BinaryLeverageSearch::FlipGains, which reads InverseDiagonal here).
TEST(MumpsLikelihoodTest, FlipRoundOnTheRanksEqualsOneProcess) {
  const Eigen::MatrixXd x = RandomPoints(2500, 2, 51);
  const int n = static_cast<int>(x.rows());
  Eigen::MatrixXd y(n, 2);
  y.col(0) = Field(x, 52).col(0);
  y.col(1) = Field(x, 53).col(0);
  Eigen::VectorXd leverage = Eigen::VectorXd::Ones(n);
  for (int i = 0; i < n; i += 11) leverage[i] = 0.0;  // some outliers flagged, some inliers too
  Kernel kernel = Kernel::Wendland(1.0, 0.07, 0.01, 1);
  kernel.set_input_scales({1.0, 1.2});
  const double lambda = 1.5;
  for (int probe_above : {1000000, 0}) {
    SCOPED_TRACE(probe_above);
    LikelihoodOptions options;
    options.mumps_min_samples = 0;
    options.probed_diagonal_above = probe_above;
    options.solver = SolverType::kMumps;
    MarginalLikelihood on_ranks(x, y, kernel, Modulation::kSmooth, options);
    options.solver = SolverType::kCholmod;
    MarginalLikelihood here(x, y, kernel, Modulation::kSmooth, options);
    LikelihoodEvaluation a, b;
    std::string error;
    ASSERT_TRUE(on_ranks.Evaluate(leverage, false, false, &a, &error)) << error;
    ASSERT_TRUE(here.Evaluate(leverage, false, false, &b, &error)) << error;
    ASSERT_STREQ(on_ranks.solver_name(), "mumps");
    EXPECT_NEAR(a.log_marginal_likelihood, b.log_marginal_likelihood,
                1e-10 * std::abs(b.log_marginal_likelihood));
    BlockMoveQuery everything;
    everything.lambda = lambda;
    everything.below = std::numeric_limits<double>::infinity();
    BlockMoves moved, reference;
    ASSERT_TRUE(on_ranks.ScoreBlockMoves(everything, &moved, &error)) << error;
    ASSERT_TRUE(here.ScoreBlockMoves(everything, &reference, &error)) << error;
    EXPECT_GT(moved.screened, 20);
    EXPECT_LT(moved.screened, n);
    EXPECT_EQ(moved.screened, static_cast<long long>(moved.samples.size()));
    if (probe_above > 0) {
      // Exact diag(K^-1) on both: MUMPS's and CHOLMOD's differ only by rounding.
      ASSERT_EQ(moved.samples, reference.samples);
      EXPECT_LT(RelativeDifference(moved.gains, reference.gains), 1e-9);
    } else {
      const Eigen::VectorXd flip =
          BinaryLeverageSearch::FlipGains(on_ranks, leverage, lambda, moved.samples);
      EXPECT_LT(RelativeDifference(moved.gains, flip), 1e-12);
    }
    // Only the samples below the bound come back.
    BlockMoveQuery worth = everything;
    worth.below = -1e-3;
    BlockMoves few;
    ASSERT_TRUE(on_ranks.ScoreBlockMoves(worth, &few, &error)) << error;
    EXPECT_EQ(few.screened, moved.screened);
    int below = 0;
    for (Eigen::Index t = 0; t < moved.gains.size(); ++t) below += moved.gains[t] < -1e-3 ? 1 : 0;
    EXPECT_EQ(static_cast<int>(few.samples.size()), below);
    EXPECT_GT(below, 0);
    // alpha, gathered on demand.
    EXPECT_LT((on_ranks.alpha() - here.alpha()).lpNorm<Eigen::Infinity>(),
              1e-10 * here.alpha().lpNorm<Eigen::Infinity>());
    EXPECT_FALSE(on_ranks.kernel_matrix().sparse_base_built());
  }
}

// The parallel analysis (PT-Scotch on every rank) orders differently but factorises the same K:
// the same log det and solves as CHOLMOD, with K assembled on the ranks. In the PT-Scotch build
// of MUMPS (found by CMake) it must really have run in parallel.
TEST(MumpsCholeskyTest, ParallelAnalysisFactorisesTheSameMatrix) {
  const Eigen::MatrixXd points = RandomPoints(4000, 2, 51);
  const int n = static_cast<int>(points.rows());
  const Kernel kernel = Kernel::Wendland(1.0, 0.05, 0.02, 1);
  KernelMatrix matrix(points, KernelMatrix::Storage::kSparse);
  matrix.SetKernel(kernel);
  const Eigen::VectorXd leverage = Eigen::VectorXd::Constant(n, 0.8);
  SparseMatrix K;
  matrix.AssembleSparse(Modulation::kSmooth, leverage, &K);
  CholmodCholesky reference;
  std::string error;
  ASSERT_TRUE(reference.AnalysePattern(K, &error)) << error;
  ASSERT_TRUE(reference.Factorize(K, &error)) << error;
  MumpsCholesky parallel(MumpsCholesky::Ordering::kPtScotch);
  ASSERT_TRUE(parallel.AnalyseKernel(kernel, points, &error)) << error;
  ASSERT_TRUE(parallel.FactorizeKernel(kernel, Modulation::kSmooth, leverage, 0.0, &error))
      << error;
#ifdef LEVGP_MUMPS_PTSCOTCH
  if (g_ranks > 1) {
    EXPECT_EQ(parallel.stats().ordering, "pt-scotch");
  }
#endif
  EXPECT_NEAR(parallel.LogDeterminant(), reference.LogDeterminant(),
              1e-10 * std::abs(reference.LogDeterminant()));
  const Eigen::MatrixXd rhs = Eigen::MatrixXd::Random(n, 2);
  const Eigen::MatrixXd x = parallel.Solve(rhs), expected = reference.Solve(rhs);
  EXPECT_LT((x - expected).norm() / expected.norm(), 1e-10);
}

// MUMPS's distributed probing (each rank its own rows of the probes and of the solutions) gives
// what the default, one n x block solve at a time, gives on CHOLMOD with the same colours and
// signs: the same estimator, to rounding. Block widths 1, 7 (a partial last block) and one block.
TEST(MumpsCholeskyTest, DistributedProbingEqualsProbingOnOneProcess) {
  const Eigen::MatrixXd points = RandomPoints(900, 2, 23);
  const Kernel kernel = Kernel::Wendland(1.0, 0.08, 0.05);
  const SparseMatrix lower = KernelLower(points, kernel);
  const DistanceColouring colouring = ColourByDistance(points, 1.5 * kernel.support_radius());
  ASSERT_GT(colouring.colours, 10);
  MumpsCholesky mumps;
  CholmodCholesky cholmod;
  std::string error;
  ASSERT_TRUE(mumps.AnalysePattern(lower, &error) && mumps.Factorize(lower, &error)) << error;
  ASSERT_TRUE(cholmod.AnalysePattern(lower, &error) && cholmod.Factorize(lower, &error)) << error;
  for (int block : {1, 7, colouring.colours}) {
    ProbingOptions options;
    options.block = block;
    options.seed = 3;
    const Eigen::VectorXd distributed = ProbedInverseDiagonal(mumps, colouring, options);
    const Eigen::VectorXd reference = ProbedInverseDiagonal(cholmod, colouring, options);
    ASSERT_EQ(distributed.size(), reference.size());
    EXPECT_LT(RelativeDifference(distributed, reference), 1e-12) << "block " << block;
  }
  // One colour per row: probing is exact, so it must equal MUMPS's own diagonal of the inverse.
  DistanceColouring each;
  each.colours = static_cast<int>(points.rows());
  for (int i = 0; i < each.colours; ++i) each.colour.push_back((i * 37) % each.colours);
  ProbingOptions wide;
  wide.block = 128;
  EXPECT_LT(RelativeDifference(ProbedInverseDiagonal(mumps, each, wide), mumps.InverseDiagonal()),
            1e-12);
  // Stopped between blocks: nothing, and the workers are still in step for the next call.
  ProbingOptions narrow;
  narrow.block = 2;
  int calls = 0;
  EXPECT_EQ(
      ProbedInverseDiagonal(mumps, colouring, narrow, [&calls] { return ++calls > 3; }).size(), 0);
  EXPECT_LT(RelativeDifference(ProbedInverseDiagonal(mumps, colouring, narrow),
                               ProbedInverseDiagonal(cholmod, colouring, narrow)),
            1e-12);
}

// Above probed_diagonal_above, diag(K^-1) on MUMPS comes from probes probe_distance (2.5) support
// radii apart: within 1.5e-3 of CHOLMOD's exact one here (about 20 neighbours per sample). The
// worst of the 1,500 entries depends on which samples share a colour: over the seeds 1-10 it was
// 0.60-1.00e-3 on one rank, 1.01-1.02e-3 on two and 0.81-0.86e-3 on three (each its own colouring).
TEST(MumpsLikelihoodTest, ProbedInverseDiagonalIsCloseToTheExactOne) {
  const Eigen::MatrixXd x = RandomPoints(1500, 2, 17);
  const Eigen::MatrixXd y = Field(x, 18);
  const Eigen::VectorXd leverage = Eigen::VectorXd::Constant(x.rows(), 0.95);
  Eigen::VectorXd diagonals[2];
  for (int solver = 0; solver < 2; ++solver) {
    LikelihoodOptions options;
    options.solver = solver == 0 ? SolverType::kMumps : SolverType::kCholmod;
    options.mumps_min_samples = 0;
    options.probed_diagonal_above = 0;
    MarginalLikelihood likelihood(x, y, Kernel::Wendland(1.0, 0.065, 0.02), Modulation::kSmooth,
                                  options);
    LikelihoodEvaluation evaluation;
    std::string error;
    ASSERT_TRUE(likelihood.Evaluate(leverage, false, false, &evaluation, &error)) << error;
    diagonals[solver] = likelihood.InverseDiagonal();
  }
  const double worst =
      ((diagonals[0] - diagonals[1]).array() / diagonals[1].array()).abs().maxCoeff();
  EXPECT_LT(worst, 1.5e-3);
  EXPECT_GT(worst, 0.0) << "probing on MUMPS should not be exact";
}

// Below mumps_min_samples a kMumps likelihood factorises with CHOLMOD in this process, and says so.
TEST(MumpsLikelihoodTest, SmallProblemsFallBackToCholmod) {
  const Eigen::MatrixXd x = RandomPoints(300, 2, 19);
  LikelihoodOptions options;
  options.solver = SolverType::kMumps;
  ASSERT_GT(options.mumps_min_samples, 300);
  MarginalLikelihood small(x, Field(x, 20), Kernel::Wendland(1.0, 0.15, 0.05), Modulation::kSmooth,
                           options);
  LikelihoodEvaluation evaluation;
  std::string error;
  EXPECT_TRUE(small.Evaluate(Eigen::VectorXd::Ones(300), false, false, &evaluation, &error))
      << error;
  EXPECT_STREQ(small.solver_name(), "cholmod");
  options.mumps_min_samples = 300;
  MarginalLikelihood at(x, Field(x, 20), Kernel::Wendland(1.0, 0.15, 0.05), Modulation::kSmooth,
                        options);
  EXPECT_STREQ(at.solver_name(), "mumps");
}

TEST(MumpsLikelihoodTest, AutoNeverPicksMumps) {
  const Eigen::MatrixXd x = RandomPoints(2000, 2, 9);
  LikelihoodOptions options;  // kAuto
  MarginalLikelihood likelihood(x, Field(x, 10), Kernel::Wendland(1.0, 0.03, 0.05),
                                Modulation::kSmooth, options);
  EXPECT_STREQ(likelihood.solver_name(), "cholmod");
}

// A global kernel on MUMPS is the full-scale model with its sparse part on the ranks: the same
// log marginal likelihood, exact leverage gradient and diagonal of K^-1 as the full-scale model on
// CHOLMOD; above probed_diagonal_above the diagonal is probed on the sparse part (close, not
// equal).
TEST(MumpsLikelihoodTest, FullScaleModelOnMumpsEqualsItOnCholmod) {
  const Eigen::MatrixXd x = RandomPoints(1200, 2, 12);
  const Eigen::MatrixXd y = Field(x, 13);
  std::mt19937 rng(14);
  std::uniform_real_distribution<double> uniform(0.3, 1.0);
  Eigen::VectorXd leverage(x.rows());
  for (Eigen::Index i = 0; i < leverage.size(); ++i) leverage[i] = uniform(rng);
  LikelihoodEvaluation evaluations[2];
  Eigen::VectorXd exact_diagonals[2], probed;
  for (int solver = 0; solver < 2; ++solver) {
    LikelihoodOptions options;
    options.solver = solver == 0 ? SolverType::kMumps : SolverType::kFullScale;
    options.mumps_min_samples = 0;
    options.full_scale.inducing_points = 60;
    options.full_scale.taper_neighbours = 25;
    MarginalLikelihood likelihood(x, y, Kernel::SquaredExponential(1.0, 0.2, 0.02),
                                  Modulation::kSmooth, options);
    std::string error;
    ASSERT_TRUE(likelihood.Evaluate(leverage, true, false, &evaluations[solver], &error)) << error;
    EXPECT_STREQ(likelihood.solver_name(), solver == 0 ? "full-scale-mumps" : "full-scale");
    exact_diagonals[solver] = likelihood.InverseDiagonal();
    if (solver == 0) {
      options.probed_diagonal_above = 0;
      MarginalLikelihood probing(x, y, Kernel::SquaredExponential(1.0, 0.2, 0.02),
                                 Modulation::kSmooth, options);
      LikelihoodEvaluation unused;
      ASSERT_TRUE(probing.Evaluate(leverage, false, false, &unused, &error)) << error;
      probed = probing.InverseDiagonal();
    }
  }
  const double lml = evaluations[1].log_marginal_likelihood;
  EXPECT_NEAR(evaluations[0].log_marginal_likelihood, lml, 1e-10 * std::abs(lml));
  EXPECT_LT(RelativeDifference(evaluations[0].leverage_gradient, evaluations[1].leverage_gradient),
            1e-9);
  EXPECT_LT(RelativeDifference(exact_diagonals[0], exact_diagonals[1]), 1e-10);
  const double worst =
      ((probed - exact_diagonals[1]).array() / exact_diagonals[1].array()).abs().maxCoeff();
  EXPECT_LT(worst, 1e-2);
  EXPECT_GT(worst, 0.0) << "probing on MUMPS should not be exact";
}

}  // namespace
}  // namespace levgp

int main(int argc, char** argv) {
  levgp::MpiSession mpi(&argc, &argv);
  if (!mpi.is_root()) return mpi.ServeWorkers() ? 0 : 1;
  levgp::g_ranks = mpi.size();
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
