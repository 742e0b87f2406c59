// The dense path's cost: the inverse every exact gradient needs (Eigen's LLT solved with the
// identity, as levgp did before, against DenseCholesky's LAPACK potri), one objective + gradient
// evaluation with the squared-exponential kernel, and the whole default `levgp fit` (RobustStart
// with fitted hyperparameters) at the sizes issue 10 names: 808 stations with 16 releases, and
// 5,000 clean samples with --kernel se. Ratios are taken between rows of one run.
#include <benchmark/benchmark.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>

#include "levgp/experiments/field.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace {

using levgp::Kernel;

// A smooth field (SE, l = 0.12) at n uniform points of the unit square, noise sd 0.1.
levgp::FieldProblem Field(int n, double outliers) {
  levgp::FieldOptions options;
  options.sensors = n;
  options.outlier_rate = outliers;
  options.length_scale = 0.12;
  options.grid = 10;
  options.seed = 2026;
  return levgp::MakeFieldProblem(options);
}

Eigen::MatrixXd KernelMatrix(int n) {
  const levgp::FieldProblem p = Field(n, 0.0);
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.0144, 0.01);
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> x = p.inputs;
  Eigen::MatrixXd K(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) K(i, j) = kernel.Evaluate(x.row(i).data(), x.row(j).data(), 2);
  K.diagonal().array() += kernel.noise_variance();
  return K;
}

void BM_InverseEigenLlt(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Eigen::MatrixXd K = KernelMatrix(n);
  for (auto _ : state) {
    const Eigen::LLT<Eigen::MatrixXd> llt(K);
    Eigen::MatrixXd inverse = llt.solve(Eigen::MatrixXd::Identity(n, n));
    benchmark::DoNotOptimize(inverse.data());
  }
}

void BM_InverseLapack(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Eigen::MatrixXd K = KernelMatrix(n);
  for (auto _ : state) {
    levgp::DenseCholesky cholesky;
    cholesky.FactorizeDense(K, nullptr);
    Eigen::MatrixXd inverse = cholesky.Inverse();
    benchmark::DoNotOptimize(inverse.data());
  }
}

BENCHMARK(BM_InverseEigenLlt)
    ->Arg(800)
    ->Arg(2000)
    ->Arg(5000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(1.0);
BENCHMARK(BM_InverseLapack)
    ->Arg(800)
    ->Arg(2000)
    ->Arg(5000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(1.0);

// One evaluation of L with its gradients in every log hyperparameter (what each LBFGS line-search
// step of a hyperparameter fit costs).
void BM_HyperGradientDenseSe(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const levgp::FieldProblem p = Field(n, 0.0);
  levgp::LikelihoodOptions options;
  options.solver = levgp::SolverType::kDense;
  levgp::MarginalLikelihood likelihood(p.inputs, p.outputs,
                                       Kernel::SquaredExponential(1.0, 0.0144, 0.01),
                                       levgp::Modulation::kSmooth, options);
  const Eigen::VectorXd g = Eigen::VectorXd::Ones(n);
  levgp::LikelihoodEvaluation evaluation;
  std::string error;
  for (auto _ : state) {
    if (!likelihood.Evaluate(g, false, true, &evaluation, &error)) {
      state.SkipWithError(error.c_str());
      break;
    }
    benchmark::DoNotOptimize(evaluation.log_marginal_likelihood);
  }
}
BENCHMARK(BM_HyperGradientDenseSe)
    ->Arg(800)
    ->Arg(2000)
    ->Arg(5000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(1.0);

// The default fit with fitted hyperparameters and the SE kernel: at 808 samples with 2 % gross
// errors, and at 5,000 clean samples.
void BM_DefaultFitSe(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  levgp::FieldProblem p = Field(n, 0.0);
  const double outliers = state.range(1) / 100.0;
  std::mt19937 engine(7);
  std::uniform_real_distribution<double> size(27.0, 70.0);
  for (int i = 0; i < n; ++i)
    if (std::uniform_real_distribution<double>(0.0, 1.0)(engine) < outliers)
      p.outputs(i, 0) += size(engine);
  levgp::LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  levgp::LeveragedGP::Summary summary;
  for (auto _ : state) {
    levgp::LeveragedGP gp(
        levgp::InitialKernel(levgp::KernelType::kSquaredExponential, p.inputs, p.outputs), options);
    if (!gp.Fit(p.inputs, p.outputs, &summary)) {
      state.SkipWithError(summary.message.c_str());
      break;
    }
  }
  state.counters["n"] = n;
  state.counters["flagged"] = summary.sparsity * n;
  state.counters["robust_steps"] = summary.robust.steps;
}
BENCHMARK(BM_DefaultFitSe)
    ->ArgNames({"n", "outlier_percent"})
    ->Args({808, 2})
    ->Args({5000, 0})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
