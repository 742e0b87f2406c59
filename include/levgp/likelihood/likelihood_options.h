// What a MarginalLikelihood is asked to be: its solver, gradient method, memory limit, threads and
// cancellation (LikelihoodOptions), apart from the likelihood itself so that the memory estimate
// and the fits' options can name them without the whole likelihood.
#ifndef LEVGP_LIKELIHOOD_LIKELIHOOD_OPTIONS_H_
#define LEVGP_LIKELIHOOD_LIKELIHOOD_OPTIONS_H_

#include <cstdint>
#include <functional>
#include <string>

#include "levgp/export.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// How the trace terms of the gradients (Eq. 8) are computed.
enum class GradientMethod {
  kExact,       ///< Trace terms from K^-1 (dense) or its sparse inverse subset (CHOLMOD).
  kStochastic,  ///< Trace terms from Rademacher probes (Hutchinson), with a standard error.
};
LEVGP_EXPORT const char* ToString(GradientMethod method);
/// Accepts "exact" and "stochastic".
LEVGP_EXPORT bool FromString(const std::string& text, GradientMethod* method);

/// Solver, gradient method and threads of a MarginalLikelihood.
struct LEVGP_EXPORT LikelihoodOptions {
  /// kMumps: MUMPS over the ranks of an MpiSession (mpi_session.h): on K of a compact kernel, or
  /// on the sparse part of the full-scale model of a non-compact one.
  /// kAuto: a compact kernel is dense for n < dense_below or when the pattern of K holds more than
  /// a share max_sparse_density of all entries, CHOLMOD otherwise; a non-compact one (SE, Matern)
  /// is dense up to full_scale_above samples and beyond it the full-scale approximation in a
  /// MarginalLikelihood, the nearest-neighbour model (kVecchia) in a LeveragedGP without groups.
  SolverType solver = SolverType::kAuto;
  int dense_below = 1500;
  /// A dense SE fit of 5,000 samples takes about 20 s and 0.8 GB; one of 20,000 would take 16x the
  /// memory and 64x the time, where the full-scale model stays within a few percent of it.
  int full_scale_above = 5000;
  /// Inducing points and taper of kFullScale.
  FullScaleOptions full_scale;
  /// Neighbours, ordering and prediction neighbours of kVecchia (LeveragedGP's nearest-neighbour
  /// model; a MarginalLikelihood itself treats kVecchia as kAuto).
  VecchiaOptions vecchia;
  double max_sparse_density = 0.25;
  GradientMethod gradient = GradientMethod::kExact;
  /// Probe vectors per evaluation for kStochastic; the standard error falls as 1/sqrt(probes).
  int probes = 64;
  /// Seed of the probes; each evaluation draws fresh probes from (seed, evaluation count).
  std::uint64_t seed = 1;
  /// diag(K^-1) on MUMPS (InverseDiagonal): above this many samples by probing
  /// (probed_diagonal.h), with colour classes at least probe_distance support radii apart; at
  /// most this many, exactly by MUMPS's entries of the inverse, whose cost grows as n^2 (0.5 s at
  /// 10^4 samples, 4.6 s at 3 x 10^4). CHOLMOD and dense are always exact.
  int probed_diagonal_above = 20000;
  /// kMumps on fewer samples than this factorises with CHOLMOD in this process instead (solver_name
  /// then says "cholmod"): below it each MUMPS step's fixed cost (the broadcasts, the scatter of K,
  /// MPI's latency) outweighs the work. A 600-sample fit with --fit-hyper took 28 s on two ranks
  /// against a few seconds with CHOLMOD; the robust start's subsample fits are that small. 0: MUMPS
  /// at every size.
  int mumps_min_samples = 20000;
  /// In support radii. K^-1 of a Wendland K decays fast; the largest relative error of a
  /// diagonal entry (5,000 2-D samples, 30 neighbours, w2 / g2 = 0.0025; 1e-4 in brackets) was
  /// 8.7e-3 (1.1e-2) at 2 radii with 69 probes, 2.5e-3 (4.7e-3) at 2.5 with 101, 3.0e-4 (5.2e-4)
  /// at 3 with 133; the probes, and their solves, grow as the square of the distance. At 10^5
  /// samples the binary fit's leverages equal CHOLMOD's exact fit's at 2.5 and 3; at 2 one of
  /// 100,000 differs (docs/scale_out.md).
  double probe_distance = 2.5;
  /// kMumps: order K's graph in parallel, PT-Scotch on every rank (MumpsCholesky::Ordering::
  /// kPtScotch), instead of sequentially on rank 0, which gathers the whole graph. Needed where
  /// the graph does not fit one rank (10^8 samples with 50 neighbours: 2.5 x 10^9 entries). On 2
  /// ranks at 10^6 samples it halved the analysis (85.5 to 41.6 s) but its ordering cost 37 %
  /// more flops per factorisation (517 to 711 Gflop, 26.8 to 35.5 s), which a fit of tens of
  /// factorisations pays many times over (docs/scale_out.md).
  bool parallel_analysis = false;
  /// OpenMP threads for assembly and gradient loops; 0 = the OpenMP default. Results are
  /// bit-identical for a fixed thread count (static schedules, per-thread partial sums added in
  /// thread order) and agree to rounding across thread counts.
  int threads = 0;
  /// Refuse (LeveragedGP::Fit/Condition, CheckMemory) a problem whose EstimateMemoryBytes exceeds
  /// this many bytes. 0 = kDefaultMemoryShare of the physical memory; infinity disables the check.
  double max_memory_bytes = 0.0;
  /// Cancellation: polled by Evaluate before it factorises and before its gradients, by the
  /// factorisation between the pieces of a selected inversion, and by every algorithm that runs
  /// long passes over a likelihood (residual and flip-gain passes, prediction batches) through
  /// MarginalLikelihood::StopRequested. Once it returns true, Evaluate fails with
  /// kCancelledMessage and the passes return early with NaN. Called only from the thread that
  /// called into the likelihood; must be cheap. LeveragedGP sets it from its own should_stop when
  /// empty. Empty: never stops.
  std::function<bool()> should_stop;

  bool IsValid(std::string* error) const;
};

/// The error of an evaluation refused because LikelihoodOptions::should_stop returned true.
inline constexpr const char* kCancelledMessage = "cancelled (should_stop)";

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_LIKELIHOOD_OPTIONS_H_
