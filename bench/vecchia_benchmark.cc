// The nearest-neighbour (Vecchia) likelihood against the CHOLMOD and full-scale paths: one
// objective with its gradients at n = 10^4, 10^5 (and 10^6 for the Vecchia one), in one run so
// that the ratios are measured on one machine state. Also the set-up each path pays once: the
// max-min ordering with the neighbour sets, CHOLMOD's symbolic analysis, the full-scale model's
// inducing points.
//
// Data: n uniform points on the unit square, y = sin(6 x1) cos(4 x2) + N(0, 0.1^2). Kernels with
// about 30 neighbours each: Vecchia Matern 3/2 (l2 = 0.01) with m = 30; CHOLMOD Wendland with
// the radius whose ball holds 30 samples; full-scale Matern 3/2 with its defaults (400 inducing
// points, taper of 50 neighbours). Gradients: Vecchia and CHOLMOD every leverage and every log
// hyperparameter (exact); full-scale every leverage (it has no hyperparameter gradient).
#include <benchmark/benchmark.h>

#include <cmath>
#include <map>
#include <random>
#include <string>

#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace {

struct Data {
  Eigen::MatrixXd x, y;
};

Data Uniform(int n) {
  std::mt19937_64 engine(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  Data d{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, 1)};
  for (int i = 0; i < n; ++i) {
    d.x.row(i) << unit(engine), unit(engine);
    d.y(i, 0) = std::sin(6 * d.x(i, 0)) * std::cos(4 * d.x(i, 1)) + normal(engine);
  }
  return d;
}

const Data& Cached(int n) {
  static std::map<int, Data> cache;
  auto it = cache.find(n);
  if (it == cache.end()) it = cache.emplace(n, Uniform(n)).first;
  return it->second;
}

// Times likelihood->Evaluate at unit leverages, with every gradient it has.
void TimeObjective(benchmark::State& state, levgp::Likelihood* likelihood) {
  const Eigen::VectorXd g = Eigen::VectorXd::Ones(likelihood->num_samples());
  levgp::LikelihoodEvaluation e;
  std::string error;
  for (auto _ : state) {
    if (!likelihood->Evaluate(g, true, likelihood->has_hyper_gradient(), &e, &error))
      state.SkipWithError(error.c_str());
    benchmark::DoNotOptimize(e.log_marginal_likelihood);
  }
  state.counters["n"] = likelihood->num_samples();
}

void BM_VecchiaObjectiveGradient(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Data& d = Cached(n);
  levgp::VecchiaOptions options;
  options.neighbours = 30;
  levgp::VecchiaLikelihood likelihood(d.x, d.y, levgp::Kernel::Matern(1.0, 0.01, 0.01, 1),
                                      levgp::Modulation::kSmooth, options);
  TimeObjective(state, &likelihood);
  state.counters["neighbours"] = 30;
}

void BM_VecchiaSetup(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Data& d = Cached(n);
  for (auto _ : state) {
    const levgp::NeighbourSets sets =
        levgp::NearestPreviousNeighbours(d.x, levgp::MaxMinOrder(d.x), 30);
    benchmark::DoNotOptimize(sets.members.data());
  }
  state.counters["n"] = n;
}

void BM_CholmodObjectiveGradient(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Data& d = Cached(n);
  levgp::Kernel kernel = levgp::Kernel::Wendland(1.0, 1.0, 0.01, 1);
  kernel.set_support_radius(levgp::RadiusForNeighbours(d.x, kernel, 30.0));
  levgp::LikelihoodOptions options;
  options.solver = levgp::SolverType::kCholmod;
  levgp::MarginalLikelihood likelihood(d.x, d.y, kernel, levgp::Modulation::kSmooth, options);
  TimeObjective(state, &likelihood);
  state.counters["nnz_L"] = static_cast<double>(likelihood.factorization_stats().nnz_factor);
}

void BM_FullScaleObjectiveGradient(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Data& d = Cached(n);
  levgp::LikelihoodOptions options;
  options.solver = levgp::SolverType::kFullScale;
  levgp::MarginalLikelihood likelihood(d.x, d.y, levgp::Kernel::Matern(1.0, 0.01, 0.01, 1),
                                       levgp::Modulation::kSmooth, options);
  TimeObjective(state, &likelihood);
}

BENCHMARK(BM_VecchiaSetup)
    ->Arg(10000)
    ->Arg(100000)
    ->Arg(1000000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);
BENCHMARK(BM_VecchiaObjectiveGradient)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_VecchiaObjectiveGradient)
    ->Arg(1000000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);
BENCHMARK(BM_CholmodObjectiveGradient)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);
BENCHMARK(BM_FullScaleObjectiveGradient)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
