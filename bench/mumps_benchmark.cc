// Objective + gradient of the sparse path, CHOLMOD against MUMPS (issue 14), on a 2-D Wendland
// field with about 50 neighbours per sample. Run it under mpirun to put MUMPS on several ranks:
//   OMP_NUM_THREADS=1 mpirun -np 2 build/bench/mumps_benchmark     (docs/scale_out.md)
// Rank 0 runs the benchmarks; the other ranks serve its MUMPS steps, so the CHOLMOD rows are one
// process whatever the rank count.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/probed_diagonal.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/linalg/mumps_cholesky.h"

namespace {

constexpr double kPi = 3.14159265358979323846;

// The Wendland support radius that gives about 50 neighbours per sample at n uniform points of
// the unit square.
double FiftyNeighbourRadius(int n) { return std::sqrt(50.0 / (kPi * n)); }

// n uniform points of the unit square with a smooth field; every tenth sample 3 higher when
// `spikes` (the same draws with and without them).
void SmoothField(int n, bool spikes, Eigen::MatrixXd* x, Eigen::MatrixXd* y) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  x->resize(n, 2);
  y->resize(n, 1);
  for (int i = 0; i < n; ++i) {
    x->row(i) << uniform(rng), uniform(rng);
    (*y)(i, 0) = std::sin(6.0 * (*x)(i, 0)) * std::cos(4.0 * (*x)(i, 1)) +
                 (spikes && i % 10 == 3 ? 3.0 : 0.0);
  }
}

// args: solver (0 CHOLMOD, 1 MUMPS), n, gradient (0 exact, 1 stochastic with 16 probes).
void BM_ObjectiveAndLeverageGradient(benchmark::State& state) {
  const bool mumps = state.range(0) == 1;
  const int n = static_cast<int>(state.range(1));
  const bool stochastic = state.range(2) == 1;
  Eigen::MatrixXd x, y;
  SmoothField(n, true, &x, &y);
  levgp::LikelihoodOptions options;
  options.solver = mumps ? levgp::SolverType::kMumps : levgp::SolverType::kCholmod;
  options.gradient =
      stochastic ? levgp::GradientMethod::kStochastic : levgp::GradientMethod::kExact;
  options.probes = 16;
  options.mumps_min_samples = 0;
  const double radius = FiftyNeighbourRadius(n);
  levgp::MarginalLikelihood likelihood(x, y, levgp::Kernel::Wendland(1.0, radius, 0.05),
                                       levgp::Modulation::kSmooth, options);
  Eigen::VectorXd leverage = Eigen::VectorXd::Constant(n, 0.9);
  levgp::LikelihoodEvaluation evaluation;
  std::string error;
  // The analysis (once per pattern) outside the timed loop: at 10^5 one iteration is all there is.
  if (!likelihood.Evaluate(leverage, false, false, &evaluation, &error)) {
    state.SkipWithError(error.c_str());
    return;
  }
  int step = 0;
  for (auto _ : state) {
    leverage[step++ % n] = 0.5;  // a new point each time: a new factorisation, never the cache
    if (!likelihood.Evaluate(leverage, true, false, &evaluation, &error)) {
      state.SkipWithError(error.c_str());
      break;
    }
    benchmark::DoNotOptimize(evaluation.log_marginal_likelihood);
  }
  state.counters["n"] = n;
  state.counters["nnz_L"] = static_cast<double>(likelihood.factorization_stats().nnz_factor);
  state.SetLabel(likelihood.solver_name());
}
BENCHMARK(BM_ObjectiveAndLeverageGradient)
    ->ArgsProduct({{0, 1}, {10000, 100000}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(2.0);

// The pieces of one robust-fit round at scale, each timed on its own (seconds, as counters):
// analysis (METIS and symbolic, once per pattern) with the first factorisation, a
// refactorisation at new leverages, a 64-column probe solve, diag(K^-1) (MUMPS: probed at
// LikelihoodOptions::probe_distance; CHOLMOD: exact), and the probes' colouring (once per
// support radius).
// args: solver (0 CHOLMOD, 1 MUMPS), n. One iteration: at 10^6 the setup alone takes minutes.
void BM_RoundPieces(benchmark::State& state) {
  const bool mumps = state.range(0) == 1;
  const int n = static_cast<int>(state.range(1));
  Eigen::MatrixXd x, y;
  SmoothField(n, false, &x, &y);
  levgp::LikelihoodOptions options;
  options.solver = mumps ? levgp::SolverType::kMumps : levgp::SolverType::kCholmod;
  options.probed_diagonal_above = 0;  // probing on MUMPS at every n; CHOLMOD stays exact
  options.mumps_min_samples = 0;
  const double radius = FiftyNeighbourRadius(n);
  levgp::MarginalLikelihood likelihood(x, y, levgp::Kernel::Wendland(1.0, radius, 0.05),
                                       levgp::Modulation::kSmooth, options);
  using Clock = std::chrono::steady_clock;
  auto seconds = [](Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double>(b - a).count();
  };
  Eigen::VectorXd leverage = Eigen::VectorXd::Constant(n, 0.9);
  levgp::LikelihoodEvaluation evaluation;
  std::string error;
  const auto t0 = Clock::now();
  if (!likelihood.Evaluate(leverage, false, false, &evaluation, &error)) {
    state.SkipWithError(error.c_str());
    return;
  }
  state.counters["analysis_s"] = seconds(t0, Clock::now());
  double factor = 0.0, solve = 0.0, colouring = 0.0, diagonal = 0.0;
  for (auto _ : state) {
    leverage[0] = leverage[0] == 0.5 ? 0.6 : 0.5;
    const auto a = Clock::now();
    if (!likelihood.Evaluate(leverage, false, false, &evaluation, &error)) {
      state.SkipWithError(error.c_str());
      return;
    }
    const auto b = Clock::now();
    const Eigen::MatrixXd probes = Eigen::MatrixXd::Ones(n, 64);
    benchmark::DoNotOptimize(likelihood.factorization().Solve(probes).sum());
    const auto c = Clock::now();
    benchmark::DoNotOptimize(likelihood.InverseDiagonal().sum());
    const auto d = Clock::now();
    benchmark::DoNotOptimize(likelihood.InverseDiagonal().sum());  // with the colouring kept
    const auto e = Clock::now();
    factor += seconds(a, b);
    solve += seconds(b, c);
    colouring += seconds(c, d) - seconds(d, e);
    diagonal += seconds(d, e);
  }
  const double iterations = static_cast<double>(state.iterations());
  state.counters["factor_s"] = factor / iterations;
  state.counters["solve64_s"] = solve / iterations;
  state.counters["diagonal_s"] = diagonal / iterations;
  state.counters["colouring_s"] = colouring / iterations;
  if (mumps) {
    // The colouring made on the ranks against the one-process colouring of the same points.
    const auto* on_ranks = dynamic_cast<const levgp::MumpsCholesky*>(&likelihood.factorization());
    const std::vector<int> colour = on_ranks ? on_ranks->row_colours() : std::vector<int>();
    state.counters["colours"] =
        colour.empty() ? 0.0 : 1.0 + *std::max_element(colour.begin(), colour.end());
    state.counters["colours_one_process"] =
        levgp::ColourByDistance(levgp::ScaledInputs(x, likelihood.kernel()),
                                options.probe_distance * radius)
            .colours;
  }
  state.counters["n"] = n;
  state.counters["nnz_L"] = static_cast<double>(likelihood.factorization_stats().nnz_factor);
  state.counters["flops"] = likelihood.factorization_stats().flops;
  state.counters["largest_front"] =
      static_cast<double>(likelihood.factorization_stats().largest_front);
  state.SetLabel(likelihood.solver_name());
}
BENCHMARK(BM_RoundPieces)
    ->ArgsProduct({{0, 1}, {25000, 100000, 250000, 500000, 1000000}})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

// The smooth field's likelihood on MUMPS at n samples (50 neighbours), factorised at g = 0.9
// (analysis included); x receives the inputs. Null after SkipWithError.
std::unique_ptr<levgp::MarginalLikelihood> FactorisedOnMumps(int n, Eigen::MatrixXd* x,
                                                             benchmark::State* state) {
  Eigen::MatrixXd y;
  SmoothField(n, false, x, &y);
  levgp::LikelihoodOptions options;
  options.solver = levgp::SolverType::kMumps;
  options.mumps_min_samples = 0;
  auto likelihood = std::make_unique<levgp::MarginalLikelihood>(
      *x, y, levgp::Kernel::Wendland(1.0, FiftyNeighbourRadius(n), 0.05),
      levgp::Modulation::kSmooth, options);
  levgp::LikelihoodEvaluation evaluation;
  std::string error;
  if (!likelihood->Evaluate(Eigen::VectorXd::Constant(n, 0.9), false, false, &evaluation, &error)) {
    state->SkipWithError(error.c_str());
    return nullptr;
  }
  return likelihood;
}

// One probe solve of `width` columns on MUMPS at n samples (50 neighbours): how the solve's cost
// grows with the block width. args: n, width.
void BM_ProbeSolveWidth(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const int width = static_cast<int>(state.range(1));
  Eigen::MatrixXd x;
  const auto likelihood = FactorisedOnMumps(n, &x, &state);
  if (!likelihood) return;
  const Eigen::MatrixXd probes = Eigen::MatrixXd::Ones(n, width);
  for (auto _ : state) benchmark::DoNotOptimize(likelihood->factorization().Solve(probes).sum());
  // Seconds per column (Google Benchmark prints an inverted rate with an "s").
  state.counters["per_column_s"] = benchmark::Counter(
      width, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_ProbeSolveWidth)
    ->ArgsProduct({{100000, 1000000}, {32, 64, 128, 192}})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(2);

// diag(K^-1) by probing on MUMPS at n samples (50 neighbours, probe_distance's default), two
// ways with the same colours and signs: the probe blocks through rank 0 (the default of
// Factorization::ProbeDiagonal: rank 0 builds each n x 64 block and receives its solution) and
// distributed (MumpsCholesky's own: each rank its rows). args: n, path (0 rank 0, 1 distributed).
void BM_ProbedDiagonalPath(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const bool distributed = state.range(1) == 1;
  Eigen::MatrixXd x;
  const auto likelihood = FactorisedOnMumps(n, &x, &state);
  if (!likelihood) return;
  const double radius = likelihood->kernel().support_radius();
  const levgp::DistanceColouring colouring =
      levgp::ColourByDistance(x, levgp::LikelihoodOptions().probe_distance * radius);
  std::mt19937_64 rng(1);
  Eigen::VectorXd sign(n);
  for (int i = 0; i < n; ++i) sign[i] = (rng() >> 63) != 0 ? 1.0 : -1.0;
  const levgp::Factorization& factorization = likelihood->factorization();
  for (auto _ : state) {
    const Eigen::VectorXd diagonal =
        distributed ? factorization.ProbeDiagonal(colouring.colour, colouring.colours, sign, 64, {})
                    : factorization.Factorization::ProbeDiagonal(colouring.colour,
                                                                 colouring.colours, sign, 64, {});
    benchmark::DoNotOptimize(diagonal.sum());
  }
  state.counters["colours"] = colouring.colours;
}
BENCHMARK(BM_ProbedDiagonalPath)
    ->ArgsProduct({{100000, 1000000}, {0, 1}})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(2);

// One refactorisation of K at new leverages on MUMPS (n samples, 50 neighbours), two ways: K
// assembled on rank 0 and its values sent to the ranks (KernelMatrix::AssembleSparse, then
// MumpsCholesky::Factorize), or assembled by each rank from its points and halo with only the
// leverages sent (MumpsCholesky::FactorizeKernel). args: n, path (0 sent, 1 on the ranks).
void BM_RefactorizationInput(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const bool on_ranks = state.range(1) == 1;
  Eigen::MatrixXd x, y;
  SmoothField(n, false, &x, &y);
  const levgp::Kernel kernel = levgp::Kernel::Wendland(1.0, FiftyNeighbourRadius(n), 0.05);
  levgp::KernelMatrix matrix(x, levgp::KernelMatrix::Storage::kSparse);
  matrix.SetKernel(kernel);
  levgp::MumpsCholesky mumps;
  std::string error;
  const bool analysed = on_ranks ? mumps.AnalyseKernel(kernel, x, &error)
                                 : mumps.AnalysePattern(matrix.sparse_base(), &error);
  if (!analysed) {
    state.SkipWithError(error.c_str());
    return;
  }
  Eigen::VectorXd leverage = Eigen::VectorXd::Constant(n, 0.9);
  levgp::SparseMatrix K;
  int step = 0;
  for (auto _ : state) {
    leverage[step++ % n] = 0.5;  // new values every time
    const bool ok =
        on_ranks ? mumps.FactorizeKernel(kernel, levgp::Modulation::kSmooth, leverage, 0.0, &error)
                 : (matrix.AssembleSparse(levgp::Modulation::kSmooth, leverage, &K),
                    mumps.Factorize(K, &error));
    if (!ok) {
      state.SkipWithError(error.c_str());
      return;
    }
  }
  state.counters["halo_points"] = static_cast<double>(on_ranks ? mumps.halo_points() : 0);
  state.counters["nnz_L"] = static_cast<double>(mumps.stats().nnz_factor);
  state.counters["flops"] = mumps.stats().flops;
  state.counters["nnz_K"] = static_cast<double>(matrix.sparse_base().nonZeros());
}
BENCHMARK(BM_RefactorizationInput)
    ->ArgsProduct({{100000, 1000000}, {0, 1}})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(3);

// The analysis on MUMPS (n samples, 50 neighbours, K assembled on the ranks), two orderings:
// METIS on rank 0 (ICNTL(28) = 1: MUMPS gathers the whole graph there) and PT-Scotch on every
// rank (ICNTL(28) = 2), with the cost of one factorisation under each ordering (factor_s), its
// fill and flops. args: n, ordering (0 METIS on rank 0, 1 PT-Scotch in parallel).
void BM_AnalysisOrdering(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const bool parallel = state.range(1) == 1;
  Eigen::MatrixXd x, y;
  SmoothField(n, false, &x, &y);
  const levgp::Kernel kernel = levgp::Kernel::Wendland(1.0, FiftyNeighbourRadius(n), 0.05);
  const Eigen::VectorXd leverage = Eigen::VectorXd::Constant(n, 0.9);
  std::string error, used;
  double factor_seconds = 0.0, nnz_factor = 0.0, flops = 0.0;
  for (auto _ : state) {
    levgp::MumpsCholesky mumps(parallel ? levgp::MumpsCholesky::Ordering::kPtScotch
                                        : levgp::MumpsCholesky::Ordering::kMetis);
    if (!mumps.AnalyseKernel(kernel, x, &error)) {
      state.SkipWithError(error.c_str());
      return;
    }
    state.PauseTiming();
    const auto started = std::chrono::steady_clock::now();
    if (!mumps.FactorizeKernel(kernel, levgp::Modulation::kSmooth, leverage, 0.0, &error)) {
      state.SkipWithError(error.c_str());
      return;
    }
    factor_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    nnz_factor = static_cast<double>(mumps.stats().nnz_factor);
    flops = mumps.stats().flops;
    used = mumps.stats().ordering;
    state.ResumeTiming();
  }
  state.counters["factor_s"] = factor_seconds;
  state.counters["nnz_L"] = nnz_factor;
  state.counters["flops"] = flops;
  state.SetLabel(used);
}
BENCHMARK(BM_AnalysisOrdering)
    ->ArgsProduct({{100000, 1000000}, {0, 1}})
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace

int main(int argc, char** argv) {
  levgp::MpiSession mpi(&argc, &argv);
  if (!mpi.is_root()) return mpi.ServeWorkers() ? 0 : 1;
  benchmark::Initialize(&argc, argv);
  benchmark::AddCustomContext("mpi_ranks", std::to_string(mpi.size()));
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
