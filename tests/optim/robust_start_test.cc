#include "levgp/optim/robust_start.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/model/leveraged_gp.h"

namespace levgp {
namespace {

// Two outputs on n points of the unit square (seeded): a smooth field, and a second one with a
// +3 spike on every `spike`-th sample; leverage 0 on every `outside`-th sample, 1 elsewhere.
struct TwoOutputs {
  Eigen::MatrixXd x, y;
  Eigen::VectorXd leverage;
};
TwoOutputs TwoOutputsWithSpikes(int n, unsigned seed, int spike, int outside) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  TwoOutputs data{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, 2), Eigen::VectorXd::Ones(n)};
  for (int i = 0; i < n; ++i) {
    data.x(i, 0) = u(engine);
    data.x(i, 1) = u(engine);
    data.y(i, 0) = std::sin(4.0 * data.x(i, 0)) + 0.1 * u(engine);
    data.y(i, 1) = std::cos(3.0 * data.x(i, 1)) + (i % spike == 0 ? 3.0 : 0.0);
  }
  for (int i = 0; i < n; i += outside) data.leverage[i] = 0.0;
  return data;
}

TEST(RobustStart, ScalesAndFactorsHaveTheirClosedForms) {
  std::mt19937 engine(7);
  std::normal_distribution<double> normal(0.0, 2.0);
  Eigen::VectorXd values(4000);
  for (Eigen::Index i = 0; i < values.size(); ++i) values[i] = normal(engine);
  EXPECT_NEAR(RobustStandardDeviation(values), 2.0, 0.1);
  // A third of the values replaced by gross errors moves the MAD scale little, var(y) a lot.
  for (Eigen::Index i = 0; i < values.size(); i += 3) values[i] = 1000.0 + i;
  EXPECT_LT(RobustStandardDeviation(values), 5.0);
  // More than half equal: the standard deviation instead of a zero MAD.
  Eigen::VectorXd tied = Eigen::VectorXd::Zero(10);
  tied[0] = 1.0;
  EXPECT_GT(RobustStandardDeviation(tied), 0.0);
  // E[z^2 | |z| <= c] by quadrature of the normal density.
  for (double c : {1.0, 2.5, 3.0}) {
    double mass = 0.0, second = 0.0;
    const int steps = 200000;
    for (int k = 0; k < steps; ++k) {
      const double z = -c + 2.0 * c * (k + 0.5) / steps;
      const double w = std::exp(-0.5 * z * z);
      mass += w;
      second += z * z * w;
    }
    EXPECT_NEAR(TrimmedNormalVariance(c), second / mass, 1e-6) << c;
  }
  EXPECT_NEAR(LambdaForFalseAlarmRate(0.0455003), 2.0, 1e-4);  // z = 2
  EXPECT_NEAR(LambdaForFalseAlarmRate(0.01), 0.5 * 2.5758293 * 2.5758293, 1e-5);
}

// The residual of every sample from the inliers equals the direct computation: leave-one-out
// within S by a GP on S without the sample, the ordinary predictive from S outside it.
TEST(RobustStart, ResidualsFromInliersMatchDirectGps) {
  const int n = 60;
  const TwoOutputs data = TwoOutputsWithSpikes(n, 3, 7, 7);
  const Eigen::MatrixXd& x = data.x;
  const Eigen::MatrixXd& y = data.y;
  const Eigen::VectorXd& g = data.leverage;
  // Kernel::Evaluate reads a point's coordinates contiguously.
  const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> points = x;
  // max_given 8 on the sparse path: each sample conditioned on its next 8 nearest inliers only
  // (the support holds about 35 here), 0 = no cap beyond the support's.
  for (const auto& [solver, max_given] : std::vector<std::pair<SolverType, int>>{
           {SolverType::kDense, 0}, {SolverType::kCholmod, 0}, {SolverType::kCholmod, 8}}) {
    SCOPED_TRACE(max_given);
    const Kernel kernel = solver == SolverType::kDense ? Kernel::SquaredExponential(1.0, 0.04, 0.01)
                                                       : Kernel::Wendland(1.0, 0.5, 0.01);
    LikelihoodOptions options;
    options.solver = solver;
    MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth, options);
    LikelihoodEvaluation evaluation;
    ASSERT_TRUE(likelihood.Evaluate(g, false, false, &evaluation, nullptr));
    ASSERT_EQ(likelihood.is_sparse(), solver == SolverType::kCholmod);
    const Eigen::MatrixXd z = ResidualsFromInliers(likelihood, g);
    for (int i = 0; i < n; ++i) {
      std::vector<int> given;
      for (int j = 0; j < n; ++j)
        if (j != i && g[j] > 0.5) given.push_back(j);
      const int s = static_cast<int>(given.size());
      Eigen::MatrixXd K(s, s);
      Eigen::VectorXd c(s);
      for (int a = 0; a < s; ++a) {
        c[a] = kernel.Evaluate(points.row(i).data(), points.row(given[a]).data(), 2);
        for (int b = 0; b < s; ++b)
          K(a, b) = kernel.Evaluate(points.row(given[a]).data(), points.row(given[b]).data(), 2);
        K(a, a) += kernel.noise_variance();
      }
      const Eigen::LLT<Eigen::MatrixXd> llt(K);
      const double variance = kernel.Evaluate(points.row(i).data(), points.row(i).data(), 2) +
                              kernel.noise_variance() - c.dot(llt.solve(c));
      for (int o = 0; o < 2; ++o) {
        Eigen::VectorXd yo(s);
        for (int a = 0; a < s; ++a) yo[a] = y(given[a], o);
        const double expected = (y(i, o) - c.dot(llt.solve(yo))) / std::sqrt(variance);
        if (solver == SolverType::kCholmod && g[i] < 0.5) {
          // The local variance of the sparse path is an upper bound: |z| never above the exact,
          // and close to it with a support of half the square.
          EXPECT_LE(std::abs(z(i, o)), std::abs(expected) + 1e-9) << "sample " << i;
          EXPECT_GE(std::abs(z(i, o)), 0.8 * std::abs(expected)) << "sample " << i;
        } else {
          EXPECT_NEAR(z(i, o), expected, 1e-8 * (1.0 + std::abs(expected)))
              << ToString(solver) << " sample " << i << " output " << o;
        }
      }
    }
  }
}

// The block residual equals the direct computation: a GP on S without the sample and its
// `neighbours` nearest samples of S (by the kernel, ties to the lower index); on the sparse path,
// a GP on the sample's other neighbours in S within the support.
TEST(RobustStart, BlockResidualsFromInliersMatchDirectGps) {
  const int n = 70, neighbours = 6;
  const TwoOutputs data = TwoOutputsWithSpikes(n, 5, 9, 9);
  const Eigen::MatrixXd& x = data.x;
  const Eigen::MatrixXd& y = data.y;
  const Eigen::VectorXd& g = data.leverage;
  const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> points = x;
  // max_given 8 on the sparse path: each sample conditioned on its next 8 nearest inliers only
  // (the support holds about 35 here), 0 = no cap beyond the support's.
  for (const auto& [solver, max_given] : std::vector<std::pair<SolverType, int>>{
           {SolverType::kDense, 0}, {SolverType::kCholmod, 0}, {SolverType::kCholmod, 8}}) {
    SCOPED_TRACE(max_given);
    const Kernel kernel = solver == SolverType::kDense ? Kernel::SquaredExponential(1.0, 0.04, 0.01)
                                                       : Kernel::Wendland(1.0, 0.4, 0.01);
    LikelihoodOptions options;
    options.solver = solver;
    MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth, options);
    LikelihoodEvaluation evaluation;
    ASSERT_TRUE(likelihood.Evaluate(g, false, false, &evaluation, nullptr));
    const Eigen::MatrixXd z = max_given > 0
                                  ? BlockResidualsFromInliers(likelihood, g, neighbours, max_given)
                                  : BlockResidualsFromInliers(likelihood, g, neighbours, n);
    ASSERT_EQ(z.rows(), n);
    int predicted_from_nothing = 0, capped = 0;
    for (int i = 0; i < n; ++i) {
      auto k = [&](int a, int b) {
        return kernel.Evaluate(points.row(a).data(), points.row(b).data(), 2);
      };
      std::vector<std::pair<double, int>> others;
      for (int j = 0; j < n; ++j)
        if (j != i && g[j] > 0.5 && (solver == SolverType::kDense || k(i, j) > 0.0))
          others.emplace_back(k(i, j), j);
      std::sort(others.begin(), others.end(), [](const auto& a, const auto& b) {
        return a.first > b.first || (a.first == b.first && a.second < b.second);
      });
      if (solver == SolverType::kCholmod && static_cast<int>(others.size()) < 2 * neighbours) {
        // Too few inliers in the support: no block residual.
        EXPECT_TRUE(std::isnan(z(i, 0)) && std::isnan(z(i, 1))) << "sample " << i;
        ++predicted_from_nothing;
        continue;
      }
      std::vector<int> given;
      for (size_t p = neighbours; p < others.size(); ++p)
        if (max_given == 0 || static_cast<int>(given.size()) < max_given)
          given.push_back(others[p].second);
      if (max_given > 0 && static_cast<int>(others.size()) - neighbours > max_given) ++capped;
      const int s = static_cast<int>(given.size());
      Eigen::MatrixXd K(s, s);
      Eigen::VectorXd c(s);
      for (int a = 0; a < s; ++a) {
        c[a] = k(i, given[a]);
        for (int b = 0; b < s; ++b) K(a, b) = k(given[a], given[b]);
        K(a, a) += kernel.noise_variance();
      }
      const Eigen::LLT<Eigen::MatrixXd> llt(K);
      const double variance =
          k(i, i) + kernel.noise_variance() - (s > 0 ? c.dot(llt.solve(c)) : 0.0);
      for (int o = 0; o < 2; ++o) {
        Eigen::VectorXd yo(s);
        for (int a = 0; a < s; ++a) yo[a] = likelihood.outputs()(given[a], o);
        const double mean = s > 0 ? c.dot(llt.solve(yo)) : 0.0;
        const double expected = (likelihood.outputs()(i, o) - mean) / std::sqrt(variance);
        EXPECT_NEAR(z(i, o), expected, 1e-7 * (1.0 + std::abs(expected)))
            << ToString(solver) << " sample " << i << " output " << o;
      }
    }
    // The sparse case must exercise both branches: most samples predicted from their outer
    // neighbours, some without a block residual.
    if (solver == SolverType::kCholmod) {
      EXPECT_LT(predicted_from_nothing, n / 2);
      EXPECT_GT(predicted_from_nothing, 0);
    }
    if (max_given > 0) {
      EXPECT_GT(capped, n / 2) << "the cap must bind for most samples";
    }
  }
}

// The group distance equals its definition: the joint predictive of the group's outputs under the
// kernel itself from its max_given nearest inliers outside it (largest B to any member, ties to
// the lower index), among all samples (dense), the members' neighbours in the support (sparse),
// or each member's max_given + 3 nearest in the scaled inputs (full-scale).
TEST(RobustStart, GroupResidualsFromInliersMatchDirectGps) {
  const int n = 120, size = 3;
  const TwoOutputs data = TwoOutputsWithSpikes(n, 9, 11, 7);
  const Eigen::MatrixXd& x = data.x;
  const Eigen::MatrixXd& y = data.y;
  const Eigen::VectorXd& g = data.leverage;
  std::vector<std::vector<int>> groups;
  for (int i = 0; i < n; i += size) groups.push_back({i, i + 1, i + 2});
  LikelihoodOptions full_scale;
  full_scale.solver = SolverType::kFullScale;
  full_scale.full_scale.inducing_points = 20;
  full_scale.full_scale.taper_neighbours = 25;
  LikelihoodOptions dense, sparse;
  dense.solver = SolverType::kDense;
  sparse.solver = SolverType::kCholmod;
  struct Case {
    Kernel kernel;
    LikelihoodOptions options;
    int max_given;
  };
  const std::vector<Case> cases = {{Kernel::SquaredExponential(1.0, 0.04, 0.01), dense, 1000},
                                   {Kernel::SquaredExponential(1.0, 0.04, 0.01), dense, 10},
                                   {Kernel::Wendland(1.0, 0.35, 0.01), sparse, 1000},
                                   {Kernel::Wendland(1.0, 0.35, 0.01), sparse, 10},
                                   {Kernel::SquaredExponential(1.0, 0.04, 0.01), full_scale, 12}};
  for (const Case& c : cases) {
    MarginalLikelihood likelihood(x, y, c.kernel, Modulation::kSmooth, c.options);
    SCOPED_TRACE(std::string(likelihood.solver_name()) + " max_given " +
                 std::to_string(c.max_given));
    const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> points = x;
    auto entry = [&](int a, int b) {
      return c.kernel.Evaluate(points.row(a).data(), points.row(b).data(), 2);
    };
    auto near = [&](int a, int b) {
      if (likelihood.is_dense()) return true;
      if (likelihood.is_sparse()) return entry(a, b) > 0.0;
      std::vector<std::pair<double, int>> by_distance;
      for (int j = 0; j < n; ++j)
        if (j != a) by_distance.emplace_back((x.row(a) - x.row(j)).squaredNorm(), j);
      std::sort(by_distance.begin(), by_distance.end());
      for (int r = 0; r < c.max_given + size; ++r)
        if (by_distance[r].second == b) return true;
      return false;
    };
    Eigen::VectorXd dof;
    const Eigen::VectorXd d2 = GroupResidualsFromInliers(likelihood, g, groups, c.max_given, &dof);
    ASSERT_EQ(d2.size(), static_cast<Eigen::Index>(groups.size()));
    int capped = 0;
    for (size_t k = 0; k < groups.size(); ++k) {
      const std::vector<int>& members = groups[k];
      std::vector<std::pair<double, int>> others;
      for (int j = 0; j < n; ++j) {
        if (g[j] < 0.5 || std::find(members.begin(), members.end(), j) != members.end()) continue;
        double best = -1.0;
        for (int i : members)
          if (near(i, j)) best = std::max(best, entry(i, j));
        if (best >= 0.0) others.emplace_back(best, j);
      }
      std::sort(others.begin(), others.end(), [](const auto& a, const auto& b) {
        return a.first > b.first || (a.first == b.first && a.second < b.second);
      });
      if (static_cast<int>(others.size()) > c.max_given) {
        others.resize(c.max_given);
        ++capped;
      }
      const int s = static_cast<int>(others.size());
      Eigen::MatrixXd K(s, s), cross(s, size), prior(size, size);
      for (int a = 0; a < s; ++a) {
        for (int b = 0; b < s; ++b) K(a, b) = entry(others[a].second, others[b].second);
        K(a, a) += c.kernel.noise_variance();
        for (int q = 0; q < size; ++q) cross(a, q) = entry(others[a].second, members[q]);
      }
      for (int p = 0; p < size; ++p)
        for (int q = 0; q < size; ++q) prior(p, q) = entry(members[p], members[q]);
      prior.diagonal().array() += c.kernel.noise_variance();
      Eigen::MatrixXd values(s, 2), own(size, 2);
      for (int a = 0; a < s; ++a) values.row(a) = likelihood.outputs().row(others[a].second);
      for (int p = 0; p < size; ++p) own.row(p) = likelihood.outputs().row(members[p]);
      const Eigen::MatrixXd solved = K.ldlt().solve(cross);
      const Eigen::MatrixXd residual = own - solved.transpose() * values;
      const Eigen::MatrixXd covariance = prior - cross.transpose() * solved;
      const double expected = (residual.transpose() * covariance.ldlt().solve(residual)).trace();
      EXPECT_NEAR(d2[k], expected, 1e-7 * (1.0 + expected)) << "group " << k;
      EXPECT_EQ(dof[k], 2.0 * size);
    }
    if (c.max_given < 100) {
      EXPECT_GT(capped, 0) << "the cap must bind";
    }
  }
}

// At the generating kernel, conditioned on all other samples, a group's distance is chi-square
// with its size times the outputs degrees of freedom: 150 groups of 4, mean 4 (its standard error
// 0.23).
TEST(RobustStart, GroupDistancesAreChiSquareAtTheTrueKernel) {
  const int n = 600, size = 4;
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.02, 0.01);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd x(n, 2), z(n, 1);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = unit(rng);
    x(i, 1) = unit(rng);
    z(i, 0) = normal(rng);
  }
  LikelihoodOptions options;
  options.solver = SolverType::kDense;
  MarginalLikelihood prior(x, z, kernel, Modulation::kSmooth, options);
  Eigen::MatrixXd K = prior.kernel_matrix().dense_base();
  K.diagonal().array() += kernel.noise_variance();
  const Eigen::MatrixXd y = Eigen::LLT<Eigen::MatrixXd>(K).matrixL() * z;
  MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth, options);
  std::vector<std::vector<int>> groups;
  for (int i = 0; i < n; i += size) groups.push_back({i, i + 1, i + 2, i + 3});
  const Eigen::VectorXd d2 =
      GroupResidualsFromInliers(likelihood, Eigen::VectorXd::Ones(n), groups, n);
  EXPECT_NEAR(d2.mean(), 4.0, 0.8);
}

// Trajectory-like groups of 5 samples along short segments, two outputs of a smooth field with
// noise sd 0.1; the groups for which `bad` holds read 3 noise sd (0.3) high throughout.
struct ShortTracks {
  static constexpr int kSize = 5;
  Eigen::MatrixXd x, y;
  std::vector<int> ids;
  std::vector<bool> bad;
};

template <typename IsBad>
ShortTracks MakeShortTracks(int count, std::uint64_t seed, IsBad is_bad) {
  const int size = ShortTracks::kSize;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  ShortTracks t{Eigen::MatrixXd(count * size, 2), Eigen::MatrixXd(count * size, 2),
                std::vector<int>(count * size), std::vector<bool>(count, false)};
  for (int g = 0; g < count; ++g) {
    t.bad[g] = is_bad(g);
    const double x0 = unit(rng), y0 = unit(rng), heading = 6.283 * unit(rng);
    for (int k = 0; k < size; ++k) {
      const int i = g * size + k;
      t.ids[i] = g;
      t.x(i, 0) = x0 + 0.02 * k * std::cos(heading);
      t.x(i, 1) = y0 + 0.02 * k * std::sin(heading);
      for (int o = 0; o < 2; ++o) {
        t.y(i, o) = std::sin(3.0 * t.x(i, 0) + o) * std::cos(2.0 * t.x(i, 1)) + 0.1 * normal(rng) +
                    (t.bad[g] ? 0.3 : 0.0);
      }
    }
  }
  return t;
}

// The robust start on the tracks (grouped or per sample): how many bad and good tracks it flags.
void CountFlaggedTracks(const ShortTracks& t, bool grouped, int* bad_flagged, int* good_flagged) {
  const int size = ShortTracks::kSize;
  RobustStart::Options options;
  Kernel kernel = Kernel::SquaredExponential(1.0, 0.05, 0.1);
  LikelihoodOptions likelihood_options;
  likelihood_options.threads = 1;
  MarginalLikelihood likelihood(t.x, t.y, kernel, Modulation::kSmooth, likelihood_options);
  Eigen::VectorXd inlier;
  RobustStart::Summary summary;
  ASSERT_TRUE(RobustStart(options).Fit(&likelihood, likelihood_options, &kernel, &inlier, &summary,
                                       grouped ? t.ids : std::vector<int>()))
      << summary.message;
  *bad_flagged = *good_flagged = 0;
  for (size_t g = 0; g < t.bad.size(); ++g) {
    int out = 0;
    for (int k = 0; k < size; ++k) out += inlier[static_cast<Eigen::Index>(g) * size + k] < 0.5;
    if (grouped) {
      EXPECT_TRUE(out == 0 || out == size) << "group " << g << " split";
    }
    if (out > 0) ++(t.bad[g] ? *bad_flagged : *good_flagged);
  }
}

// 15 of 150 tracks read high throughout: no single sample stands out, the group does. With the
// groups the robust start flags most bad groups and few good ones; per sample it flags few.
TEST(RobustStart, GroupsAddUpTheirEvidence) {
  const ShortTracks tracks = MakeShortTracks(150, 12, [](int g) { return g % 10 == 3; });
  int bad_flagged = 0, good_flagged = 0;
  CountFlaggedTracks(tracks, true, &bad_flagged, &good_flagged);
  EXPECT_GE(bad_flagged, 12);
  EXPECT_LE(good_flagged, 3);
  CountFlaggedTracks(tracks, false, &bad_flagged, &good_flagged);
  EXPECT_LE(bad_flagged, 6);
}

// 30 % of the tracks read high, consistently, so that those kept by one pass predict each other,
// and the final flags score every group given all groups the strict passes kept. (This problem
// does not tell the calibrations of the final pass apart: 39 of 60 with each. The navigation
// experiment does: with a spread of their own, the final scores flagged 28 % of 600 other-map
// trajectories among 2,000; with the strict passes' calibration 85 %.)
TEST(RobustStart, ConsistentBadGroupsDoNotHideEachOtherInTheFinalFlags) {
  const ShortTracks tracks = MakeShortTracks(200, 31, [](int g) { return g % 10 < 3; });
  int bad_flagged = 0, good_flagged = 0;
  CountFlaggedTracks(tracks, true, &bad_flagged, &good_flagged);
  EXPECT_GE(bad_flagged, 35) << "of 60";
  EXPECT_LE(good_flagged, 7) << "of 140";
}

// A smooth field sampled at n sensors with noise sd 0.1 (variance 0.01).
FieldProblem CleanField(int n, std::uint64_t seed) {
  FieldOptions options;
  options.sensors = n;
  options.outlier_rate = 0.0;
  options.seed = seed;
  options.grid = 10;
  return MakeFieldProblem(options);
}

LeveragedGP::Options DefaultFit() {
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.likelihood.threads = 1;
  return options;
}

double NaturalSd(const Eigen::MatrixXd& y) { return RobustStandardDeviation(y.col(0)); }

// Masking: a few huge releases (27-70 natural standard deviations) among natural readings must
// neither set the signal variance nor hide: the default fit flags every one of them. Maximum
// likelihood on all samples (the behaviour before RobustStart) makes them "signal".
TEST(RobustStart, HugeSpikesAreFlaggedAndDoNotSetTheSignalVariance) {
  FieldProblem problem = CleanField(300, 11);
  const double sd = NaturalSd(problem.outputs);
  const std::vector<int> spikes = {5, 40, 77, 120, 181, 222, 290};
  const std::vector<double> size = {27, 35, 41, 48, 55, 62, 70};
  for (size_t k = 0; k < spikes.size(); ++k) problem.outputs(spikes[k], 0) += size[k] * sd;
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), DefaultFit());
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(problem.inputs, problem.outputs, &summary)) << summary.message;
  for (int i : spikes) EXPECT_LT(gp.leverage()[i], 0.5) << "spike " << i << " not flagged";
  const int flagged = static_cast<int>((gp.leverage().array() < 0.5).count());
  EXPECT_LE(flagged, static_cast<int>(spikes.size()) + 3) << summary.FullReport();
  // The natural variance is about sd^2; maximum likelihood on everything gives far more.
  EXPECT_LT(gp.kernel().signal_variance(), 4.0 * sd * sd) << summary.FullReport();
}

// Swamping: on clean data the default flags almost nothing and the noise is not collapsed.
TEST(RobustStart, CleanDataKeepsItsNoiseAndFewFlags) {
  int flagged = 0, samples = 0;
  for (std::uint64_t seed : {21u, 22u, 23u}) {
    const FieldProblem problem = CleanField(400, seed);
    LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), DefaultFit());
    LeveragedGP::Summary summary;
    ASSERT_TRUE(gp.Fit(problem.inputs, problem.outputs, &summary)) << summary.message;
    flagged += static_cast<int>((gp.leverage().array() < 0.5).count());
    samples += 400;
    // True noise variance 0.01.
    EXPECT_NEAR(gp.kernel().noise_variance() / 0.01, 1.0, 0.3) << summary.FullReport();
  }
  EXPECT_LE(flagged, samples / 100);
}

// A compact kernel fitted on a subsample sees only the subsample's neighbours. A random 300 of
// 6,000 sensors under a cap of 150 neighbours keeps 7.5 per point, too few to tell the signal from
// the noise: the noise variance then collapsed (measured: w2 = 2.4e-8 here, and at 10^5 samples
// 2,400 clean sensors flagged). Windows of the nearest sensors (SubsampleFor) keep the density.
TEST(RobustStart, CompactKernelsSubsampleWithoutThinningTheNeighbours) {
  FieldOptions field;
  field.sensors = 6000;
  field.outlier_rate = 0.0;
  field.seed = 31;
  field.grid = 10;
  const FieldProblem problem = MakeFieldProblem(field);
  LeveragedGP::Options options = DefaultFit();
  options.likelihood.solver = SolverType::kCholmod;
  options.hyperparameters.subsample = 300;
  options.robust_start.on_every_sample =
      false;  // the subsampled steps (the default runs on every sample)
  LeveragedGP gp(Kernel::Wendland(1.0, 0.1, 0.1), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(problem.inputs, problem.outputs, &summary)) << summary.message;
  EXPECT_EQ(summary.robust.samples, 300);
  // True noise variance 0.01.
  EXPECT_NEAR(gp.kernel().noise_variance() / 0.01, 1.0, 0.5) << summary.FullReport();
  EXPECT_LE((gp.leverage().array() < 0.5).count(), 60) << summary.FullReport();
}

// Heavy-tailed clean residuals (Student-t noise of 3 degrees of freedom, heavier than the real
// fields' measured tails): the clean-tail threshold (4.81) flags at most 1 % of the clean
// samples (measured: 12 of 1,568), where the normal law's 1e-4 quantile (3.89) flags 29; gross
// spikes are found at both.
TEST(RobustStart, TheCleanTailThresholdHoldsTheFalseAlarmsOfHeavyTails) {
  const int n = 400, runs = 4;
  int clean_flagged[2] = {0, 0}, spikes_missed[2] = {0, 0}, clean = 0;
  for (int run = 0; run < runs; ++run) {
    FieldOptions field;
    field.sensors = n;
    field.outlier_rate = 0.0;
    field.seed = 40 + run;
    field.grid = 10;
    field.noise_sd = 0.005;  // the noise is the t law's below
    FieldProblem problem = MakeFieldProblem(field);
    std::mt19937_64 rng(7 + run);
    std::student_t_distribution<double> tail(3.0);
    std::uniform_real_distribution<double> uniform(0.0, 1.0);
    std::vector<bool> spike(n, false);
    for (int i = 0; i < n; ++i) {
      problem.outputs(i, 0) += 0.1 * tail(rng);
      if (i % 50 == 7) {  // 2 % spikes of 10-40 noise scales
        spike[i] = true;
        problem.outputs(i, 0) += (uniform(rng) < 0.5 ? -1.0 : 1.0) * (1.0 + 3.0 * uniform(rng));
      }
    }
    for (int i = 0; i < n; ++i) clean += spike[i] ? 0 : 1;
    for (int k = 0; k < 2; ++k) {
      LeveragedGP::Options options = DefaultFit();
      if (k == 1) options.robust_start.flag_threshold = 3.89;
      LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), options);
      LeveragedGP::Summary summary;
      ASSERT_TRUE(gp.Fit(problem.inputs, problem.outputs, &summary)) << summary.message;
      if (k == 0) {
        EXPECT_NE(summary.robust.flag_rule.find("Student-t"), std::string::npos);
      }
      for (int i = 0; i < n; ++i) {
        const bool flagged = gp.leverage()[i] < 0.5;
        clean_flagged[k] += !spike[i] && flagged;
        spikes_missed[k] += spike[i] && !flagged;
      }
    }
  }
  EXPECT_LE(clean_flagged[0], 0.01 * clean);
  EXPECT_GT(clean_flagged[1], 3 * clean_flagged[0] / 2 + 3) << clean_flagged[0];
  EXPECT_EQ(spikes_missed[0], 0);
  EXPECT_EQ(spikes_missed[1], 0);
}

// The final kernel is the inliers' own: maximum likelihood on the samples it leaves unflagged.
// The steps' kernel is not (fitted within trim_threshold, its noise corrected as if the residuals
// were normal): on this field's Laplace noise final_refit = false leaves w2 well off.
TEST(RobustStart, TheFinalKernelIsTheInliersOwnMaximumLikelihood) {
  const int n = 200;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::exponential_distribution<double> exponential(1.0 / 0.07);
  Eigen::MatrixXd x(n, 1), y(n, 1);
  std::vector<bool> spike(n, false);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = 10.0 * uniform(rng);
    const double laplace = (uniform(rng) < 0.5 ? -1.0 : 1.0) * exponential(rng);
    y(i, 0) = std::sin(x(i, 0)) + 0.5 * std::sin(2.3 * x(i, 0)) + laplace;
    if (i % 10 == 3) {
      spike[i] = true;
      y(i, 0) += (uniform(rng) < 0.5 ? -1.0 : 1.0) * (3.0 + 5.0 * uniform(rng));
    }
  }
  auto fitted = [&](bool final_refit, Eigen::VectorXd* leverage) {
    LeveragedGP::Options options = DefaultFit();
    options.robust_start.final_refit = final_refit;
    LeveragedGP gp(Kernel::SquaredExponential(1.0, 1.0, 0.1), options);
    LeveragedGP::Summary s;
    EXPECT_TRUE(gp.Fit(x, y, &s)) << s.message;
    for (int i = 0; i < n; ++i) {
      if (spike[i]) {
        EXPECT_LT(gp.leverage()[i], 0.5) << "spike " << i;
      }
    }
    EXPECT_LE((gp.leverage().array() < 0.5).count(), 20 + 6) << s.FullReport();
    EXPECT_EQ(s.robust.final_refits > 0, final_refit);
    if (leverage) *leverage = gp.leverage();
    return gp.kernel();
  };
  Eigen::VectorXd leverage;
  const Kernel refitted = fitted(true, &leverage);
  const Kernel steps = fitted(false, nullptr);
  std::vector<int> kept;
  for (int i = 0; i < n; ++i)
    if (leverage[i] > 0.5) kept.push_back(i);
  Eigen::MatrixXd xk(kept.size(), 1), yk(kept.size(), 1);
  for (size_t k = 0; k < kept.size(); ++k) {
    xk(k, 0) = x(kept[k], 0);
    yk(k, 0) = y(kept[k], 0);
  }
  LeveragedGP::Options plain = DefaultFit();
  plain.search.method = FitMethod::kNone;
  LeveragedGP reference(Kernel::SquaredExponential(1.0, 1.0, 0.1), plain);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(reference.Fit(xk, yk, &summary)) << summary.message;
  const double w2 = reference.kernel().noise_variance();
  EXPECT_NEAR(std::log(refitted.noise_variance() / w2), 0.0, 0.02);
  EXPECT_NEAR(std::log(refitted.length_scale2() / reference.kernel().length_scale2()), 0.0, 0.05);
  EXPECT_GT(std::abs(std::log(steps.noise_variance() / w2)), 0.05)  // the test can tell
      << steps.noise_variance() << " " << w2;
}

// Clustered errors: the 20 sensors nearest one point read 6 natural standard deviations high.
// Under leave-one-out they predict each other; with their nearest inliers left out they do not.
// The default flags most of the cluster and little else; leave-one-out alone
// (block_neighbours = 0) flags 4 of them (measured; 5 of 20 at other seeds).
TEST(RobustStart, ClusteredErrorsAreFlaggedTogether) {
  const int n = 200, size = 20;
  FieldProblem problem = CleanField(n, 31);
  const double sd = NaturalSd(problem.outputs);
  std::vector<std::pair<double, int>> by_distance;
  for (int i = 0; i < n; ++i)
    by_distance.emplace_back((problem.inputs.row(i) - problem.inputs.row(17)).squaredNorm(), i);
  std::sort(by_distance.begin(), by_distance.end());
  std::vector<int> cluster;
  for (int k = 0; k < size; ++k) cluster.push_back(by_distance[k].second);
  for (int i : cluster) problem.outputs(i, 0) += 6.0 * sd;
  auto found = [&](int block_neighbours, int* flagged) {
    LeveragedGP::Options options = DefaultFit();
    options.robust_start.block_neighbours = block_neighbours;
    // The block residuals' own test, at the normal law's threshold: at the clean-tail default
    // (4.81) 8 of the 20 are flagged (measured), the price of fewer false alarms on real fields.
    options.robust_start.flag_threshold = 3.89;
    LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), options);
    LeveragedGP::Summary summary;
    EXPECT_TRUE(gp.Fit(problem.inputs, problem.outputs, &summary)) << summary.message;
    int hits = 0;
    for (int i : cluster) hits += gp.leverage()[i] < 0.5;
    *flagged = static_cast<int>((gp.leverage().array() < 0.5).count());
    return hits;
  };
  int flagged = 0;
  const int hits = found(20, &flagged);
  EXPECT_GE(hits, 14);
  EXPECT_LE(flagged, hits + 3);
  EXPECT_LE(found(0, &flagged), 8);
}

// The kernel comparison: on a rough field (an Ornstein-Uhlenbeck path, whose covariance is the
// Matern 1/2 kernel) the exponential kernel wins by far and the spikes are still flagged; on the
// smooth field the rough kernel loses.
TEST(RobustStart, KernelCandidatesPickTheFieldsRoughness) {
  const int n = 300;
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<double> x(n);
  for (double& v : x) v = unit(rng);
  std::sort(x.begin(), x.end());
  Eigen::MatrixXd inputs(n, 1), outputs(n, 1);
  double path = normal(rng);
  for (int i = 0; i < n; ++i) {
    if (i > 0) {
      const double rho = std::exp(-(x[i] - x[i - 1]) / 0.2);
      path = rho * path + std::sqrt(1.0 - rho * rho) * normal(rng);
    }
    inputs(i, 0) = x[i];
    outputs(i, 0) = path + 0.05 * normal(rng);
  }
  const std::vector<int> spikes = {10, 100, 200};
  for (int i : spikes) outputs(i, 0) += 4.0;
  LeveragedGP::Options options = DefaultFit();
  for (int s = 0; s < 3; ++s)
    options.robust_start.kernel_candidates.push_back(Kernel::Matern(1, 1, 1, s));
  LeveragedGP gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(gp.Fit(inputs, outputs, &summary)) << summary.message;
  ASSERT_EQ(summary.robust.kernel_likelihoods.size(), 4u);
  EXPECT_EQ(summary.robust.kernel_likelihoods[0].first, "se");
  EXPECT_EQ(summary.robust.kernel_chosen, "matern12") << summary.robust.BriefReport();
  EXPECT_EQ(gp.kernel().Name(), "matern12");
  // Far ahead of SE on the same inliers (measured: hundreds of nats on 300 samples).
  EXPECT_GT(summary.robust.kernel_likelihoods[1].second,
            summary.robust.kernel_likelihoods[0].second + 20.0)
      << summary.robust.BriefReport();
  for (int i : spikes) EXPECT_LT(gp.leverage()[i], 0.5) << "spike " << i;
  EXPECT_LE((gp.leverage().array() < 0.5).count(), 6) << summary.robust.BriefReport();

  const FieldProblem smooth = CleanField(300, 21);
  LeveragedGP smooth_gp(Kernel::SquaredExponential(1.0, 0.01, 0.1), options);
  ASSERT_TRUE(smooth_gp.Fit(smooth.inputs, smooth.outputs, &summary)) << summary.message;
  EXPECT_NE(smooth_gp.kernel().Name(), "matern12") << summary.robust.BriefReport();
}

}  // namespace
}  // namespace levgp
