// The full-scale approximation (issue 11): accuracy and time of the whole default fit on a smooth
// field at n = 5,000 / 20,000 / 100,000, clean and with 10 % / 20 % gross errors; one objective +
// exact leverage gradient; and predicting 100,000 test points with variances.
//
// Field: a sample of an SE GP (g2 = 1, length scale 0.1, 2,000 random Fourier features), noise sd
// 0.05, n uniform points on the unit square; errors are spikes of +-U(2, 5). Counters: rmse of the
// predicted mean against the field on a 30 x 30 grid; rmse_clean_fit of the same default fit on
// the clean samples alone (untimed); rmse_exact_true of the dense exact GP with the true
// hyperparameters on the clean samples (untimed, n <= 20,000); recall and precision of the flags.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <random>

#include "levgp/linalg/dense_cholesky.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace {

using levgp::Kernel;

constexpr double kLength = 0.1;
constexpr double kNoiseSd = 0.05;

struct Problem {
  Eigen::MatrixXd x, y, grid;
  Eigen::VectorXd truth;
  std::vector<bool> bad;
};

Problem MakeProblem(int n, double outliers, unsigned seed) {
  std::mt19937_64 engine(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  constexpr int kFeatures = 2000;
  Eigen::MatrixXd w(kFeatures, 2);
  Eigen::VectorXd phase(kFeatures);
  for (int f = 0; f < kFeatures; ++f) {
    w(f, 0) = normal(engine) / kLength;
    w(f, 1) = normal(engine) / kLength;
    phase[f] = 2.0 * M_PI * unit(engine);
  }
  auto field = [&](const Eigen::MatrixXd& x) {
    const Eigen::MatrixXd arguments = (x * w.transpose()).rowwise() + phase.transpose();
    return Eigen::VectorXd(std::sqrt(2.0 / kFeatures) * arguments.array().cos().rowwise().sum());
  };
  Problem p;
  p.x.resize(n, 2);
  for (int i = 0; i < n; ++i) p.x.row(i) << unit(engine), unit(engine);
  p.y = field(p.x);
  p.bad.assign(n, false);
  for (int i = 0; i < n; ++i) {
    p.y(i, 0) += kNoiseSd * normal(engine);
    if (unit(engine) < outliers) {
      p.bad[i] = true;
      p.y(i, 0) += (unit(engine) < 0.5 ? -1.0 : 1.0) * (2.0 + 3.0 * unit(engine));
    }
  }
  p.grid.resize(900, 2);
  for (int a = 0; a < 30; ++a)
    for (int b = 0; b < 30; ++b)
      p.grid.row(30 * a + b) << 0.02 + a * 0.96 / 29, 0.02 + b * 0.96 / 29;
  p.truth = field(p.grid);
  return p;
}

Eigen::MatrixXd Rows(const Eigen::MatrixXd& m, const std::vector<bool>& bad, bool keep_bad) {
  Eigen::MatrixXd out(m.rows(), m.cols());
  int k = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    if (bad[i] == keep_bad) out.row(k++) = m.row(i);
  return out.topRows(k);
}

double Rmse(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return std::sqrt((a - b).squaredNorm() / a.size());
}

bool DefaultFit(const Eigen::MatrixXd& x, const Eigen::MatrixXd& y, levgp::LeveragedGP* gp,
                levgp::LeveragedGP::Summary* summary) {
  levgp::LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  *gp = levgp::LeveragedGP(levgp::InitialKernel(levgp::KernelType::kSquaredExponential, x, y),
                           options);
  return gp->Fit(x, y, summary);
}

// The exact GP with the true hyperparameters on (x, y), its mean at the grid (dense, LAPACK).
Eigen::VectorXd ExactTrue(const Eigen::MatrixXd& x, const Eigen::MatrixXd& y,
                          const Eigen::MatrixXd& grid) {
  const Kernel kernel = Kernel::SquaredExponential(1.0, kLength * kLength, kNoiseSd * kNoiseSd);
  const levgp::RowMajorMatrix points = x, test = grid;
  const int n = static_cast<int>(x.rows());
  Eigen::MatrixXd K(n, n);
#pragma omp parallel for schedule(dynamic, 64)
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i)
      K(i, j) = kernel.Evaluate(points.row(i).data(), points.row(j).data(), 2);
  K.diagonal().array() += kernel.noise_variance();
  levgp::DenseCholesky cholesky;
  if (!cholesky.FactorizeDense(K, nullptr)) return Eigen::VectorXd();
  K.resize(0, 0);
  const Eigen::VectorXd alpha = cholesky.Solve(y);
  Eigen::VectorXd mean(grid.rows());
  for (Eigen::Index t = 0; t < grid.rows(); ++t) {
    double s = 0.0;
    for (int i = 0; i < n; ++i)
      s += kernel.Evaluate(test.row(t).data(), points.row(i).data(), 2) * alpha[i];
    mean[t] = s;
  }
  return mean;
}

levgp::LeveragedGP::Options FullScaleOptions() {
  levgp::LeveragedGP::Options options;
  options.likelihood.solver = levgp::SolverType::kFullScale;
  return options;
}

void BM_FullScaleDefaultFit(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const double outliers = state.range(1) / 100.0;
  const Problem p = MakeProblem(n, outliers, 11);
  levgp::LeveragedGP gp(Kernel::SquaredExponential(1.0, 1.0, 1.0));
  levgp::LeveragedGP::Summary summary;
  for (auto _ : state) {
    if (!DefaultFit(p.x, p.y, &gp, &summary)) {
      state.SkipWithError(summary.message.c_str());
      return;
    }
  }
  Eigen::MatrixXd mean;
  std::string error;
  gp.PredictMean(p.grid, &mean, &error);
  state.counters["rmse"] = Rmse(mean.col(0), p.truth);
  int flagged = 0, hits = 0, bad = 0;
  for (int i = 0; i < n; ++i) {
    const bool flag = gp.leverage()[i] < 0.5;
    flagged += flag;
    hits += flag && p.bad[i];
    bad += p.bad[i];
  }
  state.counters["flagged"] = flagged;
  if (bad > 0) {
    state.counters["recall"] = static_cast<double>(hits) / bad;
    state.counters["precision"] = flagged > 0 ? static_cast<double>(hits) / flagged : 0.0;
  }
  state.counters["full_scale"] = summary.solver == "full-scale";
  const Eigen::MatrixXd clean_x = Rows(p.x, p.bad, false), clean_y = Rows(p.y, p.bad, false);
  if (bad > 0) {
    levgp::LeveragedGP clean(Kernel::SquaredExponential(1.0, 1.0, 1.0));
    levgp::LeveragedGP::Summary clean_summary;
    if (DefaultFit(clean_x, clean_y, &clean, &clean_summary) &&
        clean.PredictMean(p.grid, &mean, &error))
      state.counters["rmse_clean_fit"] = Rmse(mean.col(0), p.truth);
  }
  if (n <= 20000) {
    const Eigen::VectorXd exact = ExactTrue(clean_x, clean_y, p.grid);
    if (exact.size() > 0) state.counters["rmse_exact_true"] = Rmse(exact, p.truth);
  }
}
BENCHMARK(BM_FullScaleDefaultFit)
    ->ArgNames({"n", "outlier_percent"})
    ->Args({5000, 0})
    ->Args({20000, 0})
    ->Args({5000, 10})
    ->Args({5000, 20})
    ->Args({20000, 10})
    ->Args({20000, 20})
    ->Args({100000, 10})
    ->Args({100000, 20})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

// One objective + exact leverage gradient at 10 % flagged (binary) leverages, fixed true kernel;
// and the inverse diagonal the robust start's residuals need. Taper neighbours as given.
void BM_FullScaleObjectiveGradient(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Problem p = MakeProblem(n, 0.1, 12);
  Eigen::VectorXd g(n);
  for (int i = 0; i < n; ++i) g[i] = p.bad[i] ? 0.0 : 1.0;
  levgp::LikelihoodOptions options = FullScaleOptions().likelihood;
  options.full_scale.taper_neighbours = static_cast<double>(state.range(1));
  levgp::MarginalLikelihood likelihood(
      p.x, p.y, Kernel::SquaredExponential(1.0, kLength * kLength, kNoiseSd * kNoiseSd),
      levgp::Modulation::kSmooth, options);
  levgp::LikelihoodEvaluation evaluation;
  std::string error;
  double inverse_seconds = 0.0;
  for (auto _ : state) {
    // A flipped sample each time (binary leverages stay binary), so that nothing is cached.
    const int flip = static_cast<int>(state.iterations()) % n;
    g[flip] = 1.0 - g[flip];
    if (!likelihood.Evaluate(g, true, false, &evaluation, &error)) {
      state.SkipWithError(error.c_str());
      return;
    }
    const auto started = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(likelihood.factorization().InverseDiagonal().data());
    inverse_seconds +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  }
  state.counters["nnz_factor"] = static_cast<double>(likelihood.factorization_stats().nnz_factor);
  state.counters["inverse_diagonal_seconds"] = inverse_seconds / state.iterations();
}
BENCHMARK(BM_FullScaleObjectiveGradient)
    ->ArgNames({"n", "taper_neighbours"})
    ->Args({20000, 25})
    ->Args({20000, 50})
    ->Args({100000, 25})
    ->Args({100000, 50})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(2);

// Predicting 100,000 test points with variances from a model conditioned on n samples.
void BM_FullScalePredictWithVariance(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const int q = static_cast<int>(state.range(1));
  const Problem p = MakeProblem(n, 0.0, 13);
  levgp::LeveragedGP gp(Kernel::SquaredExponential(1.0, kLength * kLength, kNoiseSd * kNoiseSd),
                        FullScaleOptions());
  std::string error;
  if (!gp.Condition(p.x, p.y, Eigen::VectorXd::Ones(n), &error)) {
    state.SkipWithError(error.c_str());
    return;
  }
  std::mt19937_64 engine(3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Eigen::MatrixXd test(q, 2);
  for (int t = 0; t < q; ++t) test.row(t) << unit(engine), unit(engine);
  levgp::Prediction prediction;
  for (auto _ : state) {
    if (!gp.Predict(test, &prediction, &error)) {
      state.SkipWithError(error.c_str());
      return;
    }
  }
}
BENCHMARK(BM_FullScalePredictWithVariance)
    ->ArgNames({"n", "test"})
    ->Args({20000, 100000})
    ->Args({100000, 100000})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
