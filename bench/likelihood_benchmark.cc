// Objective + full gradient per iteration, and whole robust fits, on 2-D point clouds with about 30
// neighbours per point (Wendland radius sqrt(30 / (pi n)) on the unit square). The dense and the
// sparse path see the same matrix, so their ratio is the price of density alone.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cmath>
#include <random>

#include "levgp/experiments/field.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/model/leveraged_gp.h"

namespace {

using levgp::FieldOptions;
using levgp::FieldProblem;
using levgp::GradientMethod;
using levgp::Kernel;
using levgp::LikelihoodEvaluation;
using levgp::LikelihoodOptions;
using levgp::MarginalLikelihood;
using levgp::Modulation;
using levgp::SolverType;

FieldProblem Problem(int n) {
  FieldOptions options;
  options.sensors = n;
  options.outlier_rate = 0.1;
  options.length_scale = 0.05;
  options.features = 300;
  options.grid = 20;
  options.seed = 2026;
  return levgp::MakeFieldProblem(options);
}

Kernel ThirtyNeighbours(int n) { return Kernel::Wendland(1.0, std::sqrt(30.0 / (M_PI * n)), 0.01); }

Eigen::VectorXd Leverage(int n, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.5, 1.0);
  Eigen::VectorXd g(n);
  for (int i = 0; i < n; ++i) g[i] = u(engine);
  return g;
}

double PeakMegabytes() {
  rusage usage;
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;  // kilobytes on Linux
}

void ObjectiveAndGradient(benchmark::State& state, SolverType solver, GradientMethod gradient) {
  const int n = static_cast<int>(state.range(0));
  const FieldProblem p = Problem(n);
  LikelihoodOptions options;
  options.solver = solver;
  options.gradient = gradient;
  options.probes = 64;
  MarginalLikelihood likelihood(p.inputs, p.outputs, ThirtyNeighbours(n), Modulation::kSmooth,
                                options);
  // Two leverage vectors in turn, so that no evaluation reuses the previous factorisation.
  const Eigen::VectorXd a = Leverage(n, 1), b = Leverage(n, 2);
  LikelihoodEvaluation evaluation;
  std::string error;
  likelihood.Evaluate(b, false, false, &evaluation, &error);  // symbolic analysis outside the loop
  bool use_a = true;
  for (auto _ : state) {
    if (!likelihood.Evaluate(use_a ? a : b, true, true, &evaluation, &error)) {
      state.SkipWithError(error.c_str());
      break;
    }
    use_a = !use_a;
    benchmark::DoNotOptimize(evaluation.log_marginal_likelihood);
  }
  state.counters["n"] = n;
  state.counters["nnz_K"] = static_cast<double>(likelihood.kernel_matrix().NonZeros());
  state.counters["nnz_L"] = static_cast<double>(likelihood.factorization_stats().nnz_factor);
}

void BM_ObjectiveGradientDense(benchmark::State& state) {
  ObjectiveAndGradient(state, SolverType::kDense, GradientMethod::kExact);
}
void BM_ObjectiveGradientCholmodExact(benchmark::State& state) {
  ObjectiveAndGradient(state, SolverType::kCholmod, GradientMethod::kExact);
}
void BM_ObjectiveGradientCholmodStochastic(benchmark::State& state) {
  ObjectiveAndGradient(state, SolverType::kCholmod, GradientMethod::kStochastic);
}

BENCHMARK(BM_ObjectiveGradientDense)
    ->Arg(1000)
    ->Arg(2000)
    ->Arg(5000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(2.0);
BENCHMARK(BM_ObjectiveGradientCholmodExact)
    ->Arg(1000)
    ->Arg(2000)
    ->Arg(5000)
    ->Arg(10000)
    ->Arg(20000)
    ->Arg(50000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(2.0);
BENCHMARK(BM_ObjectiveGradientCholmodStochastic)
    ->Arg(1000)
    ->Arg(5000)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(2.0);

// A whole robust fit at fixed hyperparameters: the paper's PLM with l1 (method 0), or levgp's
// default binary search (method 1), or PLM with stochastic gradients of `probes` probes (method 2),
// or PLM with FISTA instead of the inertial momentum (method 3).
void BM_RobustFit(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const int method = static_cast<int>(state.range(1));
  const int probes = static_cast<int>(state.range(2));
  const FieldProblem p = Problem(n);
  levgp::LeveragedGP::Options options;
  options.search.method = method == 1 ? levgp::FitMethod::kBinary : levgp::FitMethod::kProximal;
  // Method 3: the paper's PLM with FISTA's extrapolation instead of the default inertial term.
  if (method == 3) options.search.proximal.acceleration = levgp::Acceleration::kFista;
  if (method == 2) {
    options.likelihood.gradient = GradientMethod::kStochastic;
    options.likelihood.probes = probes;
  }
  levgp::LeveragedGP::Summary summary;
  double rmse = 0.0, recall = 0.0, precision = 0.0;
  for (auto _ : state) {
    levgp::LeveragedGP gp(ThirtyNeighbours(n), options);
    if (!gp.Fit(p.inputs, p.outputs, &summary)) {
      state.SkipWithError(summary.message.c_str());
      break;
    }
    state.PauseTiming();
    levgp::Prediction prediction;
    std::string error;
    gp.Predict(p.grid_inputs, &prediction, &error);
    rmse = levgp::Rmse(prediction.mean.col(0), p.grid_truth);
    levgp::DetectionScores(gp.leverage(), p.is_outlier, 0.5, &recall, &precision);
    state.ResumeTiming();
  }
  state.counters["n"] = n;
  state.counters["objective"] = summary.final_objective;
  state.counters["iterations"] = summary.optimizer.empty() ? summary.binary.back().rounds
                                                           : summary.optimizer.back().iterations;
  state.counters["sparsity"] = summary.sparsity;
  if (!summary.optimizer.empty()) {
    int evaluations = 0, gradients = 0, backtracks = 0;
    for (const auto& s : summary.optimizer) {
      evaluations += s.evaluations;
      gradients += s.gradient_evaluations;
      backtracks += s.backtracks;
    }
    state.counters["evaluations"] = evaluations;
    state.counters["gradient_evaluations"] = gradients;
    state.counters["backtracks"] = backtracks;
  }
  state.counters["rmse"] = rmse;
  state.counters["recall"] = recall;
  state.counters["precision"] = precision;
  state.counters["peak_MB"] = PeakMegabytes();
}

BENCHMARK(BM_RobustFit)
    ->ArgNames({"n", "method", "probes"})
    ->Args({10000, 0, 0})
    ->Args({100000, 0, 0})
    ->Args({10000, 3, 0})
    ->Args({100000, 3, 0})
    ->Args({10000, 1, 0})
    ->Args({100000, 1, 0})
    ->Args({10000, 2, 16})
    ->Args({10000, 2, 64})
    ->Args({10000, 2, 256})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
