#include "levgp/likelihood/marginal_likelihood.h"

#include <unistd.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <exception>
#include <iomanip>
#include <limits>
#include <new>
#include <random>
#include <sstream>
#include <stdexcept>

#include "kernels/blas.h"
#include "kernels/neighbour_conditional.h"
#include "kernels/parallel.h"
#include "kernels/sampled_pairs.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/low_rank_update.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/linalg/mumps_cholesky.h"
#include "levgp/linalg/rank_tasks.h"
#include "linalg/probe_signs.h"

namespace levgp {
namespace {

// q = cos(pi/2 g) and p = sin(pi/2 g) of the smooth modulation, exactly 0 and 1 at binary g.
void ModulationHalves(const Eigen::VectorXd& leverage, Eigen::VectorXd* q, Eigen::VectorXd* p,
                      bool* binary) {
  const Eigen::Index n = leverage.size();
  q->resize(n);
  p->resize(n);
  *binary = true;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double g = leverage[i];
    if (g == 1.0) {
      (*q)[i] = 0.0;
      (*p)[i] = 1.0;
    } else if (g == 0.0) {
      (*q)[i] = 1.0;
      (*p)[i] = 0.0;
    } else {
      (*q)[i] = std::cos(0.5 * M_PI * g);
      (*p)[i] = std::sin(0.5 * M_PI * g);
      *binary = false;
    }
  }
}

constexpr double kLog2Pi = 1.8378770664093454836;
// Fixed work partitions of the gradient loops (see ForEachEntry): results do not depend on the
// thread count; at most this many threads share a gradient. The stochastic path keeps a
// probes x n buffer per part, hence fewer parts.
constexpr int kExactGradientParts = 16;
constexpr int kStochasticGradientParts = 4;
// Samples on the ranks, at most: sample ids are ints on the ranks, with room for halos.
constexpr long long kMaxSamplesOnRanks = std::numeric_limits<int>::max() / 2;

// The jitter policy of FactorizeWithJitter, on the dense matrix (shifted in place).
bool FactorizeDenseWithJitter(DenseCholesky* cholesky, Eigen::MatrixXd* K, double* jitter,
                              std::string* error) {
  double applied = 0.0;
  return RetryWithJitter(
      std::abs(K->diagonal().mean()),
      [&](double added, std::string* attempt_error) {
        K->diagonal().array() += added - applied;
        applied = added;
        return cholesky->FactorizeDense(*K, attempt_error);
      },
      jitter, error);
}

// Draws the n x p Rademacher probes of one evaluation; serial, so results do not depend on threads.
Eigen::MatrixXd RademacherProbes(int n, int probes, std::uint64_t seed, int evaluation) {
  Eigen::MatrixXd z(n, probes);
  for (int p = 0; p < probes; ++p) {
    for (int w = 0; 64 * w < n; ++w) {
      const std::uint64_t bits = internal::ProbeSignWord(seed, evaluation, p, w);
      for (int i = 64 * w; i < std::min(n, 64 * w + 64); ++i)
        z(i, p) = (bits >> (i & 63)) & 1ULL ? 1.0 : -1.0;
    }
  }
  return z;
}

}  // namespace

const char* ToString(GradientMethod method) {
  return method == GradientMethod::kStochastic ? "stochastic" : "exact";
}

bool FromString(const std::string& text, GradientMethod* method) {
  if (text == "exact") {
    *method = GradientMethod::kExact;
  } else if (text == "stochastic") {
    *method = GradientMethod::kStochastic;
  } else {
    return false;
  }
  return true;
}

bool LikelihoodOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (dense_below < 0) return fail("dense_below must be non-negative");
  if (!(max_sparse_density > 0.0 && max_sparse_density <= 1.0))
    return fail("max_sparse_density must lie in (0, 1]");
  if (probes < 2) return fail("probes must be at least 2 (the standard error needs two)");
  if (threads < 0) return fail("threads must be non-negative (0 = OpenMP default)");
  if (!(max_memory_bytes >= 0.0)) return fail("max_memory_bytes must be >= 0 (0 = default share)");
  if (full_scale_above < 0) return fail("full_scale_above must be non-negative");
  if (probed_diagonal_above < 0) return fail("probed_diagonal_above must be non-negative");
  if (mumps_min_samples < 0) return fail("mumps_min_samples must be non-negative");
  if (!(probe_distance > 0.0 && std::isfinite(probe_distance)))
    return fail("probe_distance must be a positive number of support radii");
  if (solver == SolverType::kMumps && !HasMumps())
    return fail(
        "solver mumps needs levgp built with MPI and MUMPS (CMake LEVGP_WITH_MPI=ON; Debian: "
        "apt-get install libmumps-dev libopenmpi-dev openmpi-bin)");
  std::string full_scale_error;
  if (!full_scale.IsValid(&full_scale_error)) return fail(full_scale_error);
  std::string vecchia_error;
  if (!vecchia.IsValid(&vecchia_error)) return fail("vecchia." + vecchia_error);
  return true;
}

double PhysicalMemoryBytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES);
  const long page_size = ::sysconf(_SC_PAGESIZE);
  if (pages <= 0 || page_size <= 0) return 0.0;
  return static_cast<double>(pages) * static_cast<double>(page_size);
}

std::string FormatBytes(double bytes) {
  static const char* const kUnits[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  int unit = 0;
  while (bytes >= 1024.0 && unit < 6) {
    bytes /= 1024.0;
    ++unit;
  }
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << bytes << " " << kUnits[unit];
  return s.str();
}

namespace {

// Per-sample arrays: inputs (two copies, one row-major), outputs and alpha, leverages, gradients;
// plus the program itself, whatever n: 13 MB resident before any data (code, the C++ and
// OpenMP runtimes) and OpenBLAS's per-thread buffers once a fit's first BLAS-3 call touches
// them. Measured: a 1,000-sample dense fit peaked 20 MiB above its matrices
// (docs/reliability.md); without this share the estimate was 0.61 of the peak there.
constexpr double kProgramBytes = 20.0 * 1024.0 * 1024.0;
double PerSampleBytes(double n, double d, double m) {
  return kProgramBytes + 8.0 * n * (2.0 * d + 3.0 * m + 8.0);
}

// The sparse path's estimate from n, d, m and the mean number of other samples inside the
// support around the sampled rows.
double SparseEstimate(double n, double d, double m, double others) {
  const double density = n > 1.0 ? std::min(1.0, std::max(0.0, others) / (n - 1.0)) : 1.0;
  // Lower triangle with the diagonal.
  const double nnz = n + 0.5 * density * n * (n - 1.0);
  // Nested dissection's fill per entry of K: about log2 n on 2-D-like patterns. In d >= 3
  // dimensions the top separators are dense fronts of about (n / nb)^((d-1)/d) support balls of nb
  // samples each, so the fill per entry grows as (n / nb)^((d-2)/d). The constant 6 is fitted to
  // the four factors measured (docs/reliability.md): 4-D at 10^4 and 3 x 10^4 samples with 150
  // neighbours (fill 56 and 88 per entry), 4-D at 10^5 with 44 (230) and 3-D at 10^5 with 48
  // (81); the rule gives 49, 85, 287 and 77.
  const double neighbours = std::max(1.0, density * (n - 1.0));
  const double fill =
      std::max(3.0 + std::log2(std::max(2.0, n)),
               d >= 3.0 ? 6.0 * std::pow(std::max(1.0, n / neighbours), (d - 2.0) / d) : 0.0);
  return PerSampleBytes(n, d, m) + 4.0 * 12.0 * nnz + 12.0 * fill * nnz;
}

// The rows whose neighbours the sparse estimate counts: up to 256, evenly spaced.
long long EstimateStride(long long n) { return std::max(1LL, n / 256); }

}  // namespace

double EstimateMemoryBytes(const Eigen::MatrixXd& inputs, int num_outputs, const Kernel& kernel,
                           const LikelihoodOptions& options, KernelMatrix::Storage* storage) {
  const double n = static_cast<double>(inputs.rows());
  const double d = static_cast<double>(inputs.cols());
  const double m = std::max(1, num_outputs);
  const KernelMatrix::Storage chosen = ChooseStorage(inputs, kernel, options);
  if (storage) *storage = chosen;
  const double per_sample = PerSampleBytes(n, d, m);
  if (chosen == KernelMatrix::Storage::kDense) return per_sample + 4.0 * 8.0 * n * n;
  if (chosen == KernelMatrix::Storage::kFullScale) {
    // U, then W, Z = A^-1 W and V (n x 2m each) while the low rank is set, and the taper's pattern
    // (taper_neighbours per sample) with its factor, as on the sparse path.
    const double rank = std::min<double>(options.full_scale.inducing_points, std::floor(n / 2.0));
    const double nnz = n * (1.0 + 0.5 * options.full_scale.taper_neighbours);
    const double fill = 3.0 + std::log2(std::max(2.0, n));
    return per_sample + 8.0 * n * rank * 7.0 + 4.0 * 12.0 * nnz + 12.0 * fill * nnz;
  }
  // Neighbours inside the support, counted exactly for up to 256 evenly spaced samples against all
  // samples (a k-d tree in the pattern's scaled coordinates). The 200 x 200 sampled pairs used
  // before saw about 2 pairs inside at 10^6 samples and 50 neighbours, and the estimate went with
  // that luck: 1.55x the measured peak there (docs/reliability.md).
  const Eigen::MatrixXd scaled = ScaledInputs(inputs, kernel);
  const int rows = static_cast<int>(inputs.rows());
  const int stride = static_cast<int>(EstimateStride(rows));
  Eigen::MatrixXd queries((rows + stride - 1) / stride, inputs.cols());
  for (int q = 0; q < queries.rows(); ++q) queries.row(q) = scaled.row(q * stride);
  const SparseMatrix near =
      RadiusSearch(scaled).Cross(queries, kernel.support_radius(), options.threads);
  const double others = static_cast<double>(near.nonZeros() - queries.rows()) / queries.rows();
  return SparseEstimate(n, d, m, others);
}

double EstimateMemoryBytes(const RankSamples& samples, const Kernel& kernel) {
  const long long n = samples.n;
  std::vector<long long> rows;
  for (long long r = 0; r < n; r += EstimateStride(n)) rows.push_back(r);
  Eigen::MatrixXd queries, unused;
  GatherRankRows(samples, rows, &queries, &unused);
  const std::vector<long long> counts =
      CountWithin(samples, queries, kernel.input_scales(), kernel.support_radius());
  long long inside = 0;
  for (long long count : counts) inside += count;
  const double others = queries.rows() > 0 ? static_cast<double>(inside - queries.rows()) /
                                                 static_cast<double>(queries.rows())
                                           : 0.0;
  return SparseEstimate(static_cast<double>(n), samples.dims, std::max(1, samples.outputs), others);
}

namespace {

// CheckMemory's limit: max_memory_bytes, or the default share of `physical` bytes (0 when
// unknown: no refusal); infinity for none. *source names it for the message.
double MemoryLimit(const LikelihoodOptions& options, double physical, std::string* source) {
  if (options.max_memory_bytes != 0.0) {
    *source = "the limit";
    return options.max_memory_bytes;
  }
  *source = "the default limit (75% of physical memory)";
  const double limit = kDefaultMemoryShare * physical;
  return limit > 0.0 ? limit : std::numeric_limits<double>::infinity();
}

std::string RefusalMessage(long long n, KernelMatrix::Storage storage, const Kernel& kernel,
                           double need, const std::string& what, const std::string& source,
                           double limit) {
  std::ostringstream s;
  s << "refusing a problem of n = " << n << " samples: the "
    << (storage == KernelMatrix::Storage::kDense ? "dense" : "sparse")
    << " path needs an estimated " << FormatBytes(need) << what << ", above " << source << " of "
    << FormatBytes(limit) << " (raise it with --max-memory or LikelihoodOptions::max_memory_bytes"
    << (storage == KernelMatrix::Storage::kDense && kernel.IsCompact()
            ? ", or use the sparse path with a smaller support radius"
            : (kernel.IsCompact() ? ", or shrink the support radius"
                                  : ", or use the compact Wendland kernel"))
    << ")";
  return s.str();
}

// Per rank: how many ranks share its machine, and the machine's physical memory.
std::vector<double> MachineShares() {
  return GatherValues({static_cast<double>(RanksOnThisMachine()), PhysicalMemoryBytes()});
}

void MachineTask() { MachineShares(); }

constexpr int kMachineTask = 11;
[[maybe_unused]] const bool kMachineRegistered =
    (RegisterRankTask(kMachineTask, &MachineTask), true);

}  // namespace

bool CheckMemory(const Eigen::MatrixXd& inputs, int num_outputs, const Kernel& kernel,
                 const LikelihoodOptions& options, std::string* error) {
  std::string source;
  const double limit = MemoryLimit(options, PhysicalMemoryBytes(), &source);
  if (std::isinf(limit)) return true;
  KernelMatrix::Storage storage;
  const double need = EstimateMemoryBytes(inputs, num_outputs, kernel, options, &storage);
  if (need <= limit) return true;
  if (error) *error = RefusalMessage(inputs.rows(), storage, kernel, need, "", source, limit);
  return false;
}

bool CheckMemory(const RankSamples& samples, const Kernel& kernel, const LikelihoodOptions& options,
                 std::string* error) {
  StartRankTask(kMachineTask);
  const std::vector<double> machines = MachineShares();
  const int ranks = RankCount();
  const double need = EstimateMemoryBytes(samples, kernel) / ranks;
  for (int r = 0; r < ranks; ++r) {
    const double sharing = machines[2 * static_cast<size_t>(r)];
    std::string source;
    // A limit given is per process; the default one is the machine's, shared by its ranks.
    const double limit =
        MemoryLimit(options, machines[2 * static_cast<size_t>(r) + 1] / sharing, &source);
    if (std::isinf(limit) || need <= limit) continue;
    if (error) {
      std::ostringstream what;
      if (ranks > 1) {
        what << " on each of " << ranks << " ranks (" << static_cast<int>(sharing)
             << " of them on rank " << r << "'s machine)";
      }
      const bool split = options.max_memory_bytes == 0.0 && sharing > 1.0;
      *error = RefusalMessage(samples.n, KernelMatrix::Storage::kSparse, kernel, need, what.str(),
                              source + (split ? " split among them" : ""), limit);
    }
    return false;
  }
  return true;
}

KernelMatrix::Storage ChooseStorage(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                                    const LikelihoodOptions& options) {
  if (options.solver == SolverType::kFullScale) return KernelMatrix::Storage::kFullScale;
  // On MUMPS a global kernel is the full-scale model, its sparse part on the ranks.
  if (options.solver == SolverType::kMumps && !kernel.IsCompact())
    return KernelMatrix::Storage::kFullScale;
  if (!kernel.IsCompact() && options.solver == SolverType::kAuto &&
      inputs.rows() > options.full_scale_above)
    return KernelMatrix::Storage::kFullScale;
  if (options.solver == SolverType::kDense || !kernel.IsCompact())
    return KernelMatrix::Storage::kDense;
  if (options.solver == SolverType::kCholmod || options.solver == SolverType::kMumps)
    return KernelMatrix::Storage::kSparse;
  const int n = static_cast<int>(inputs.rows());
  if (n < options.dense_below) return KernelMatrix::Storage::kDense;
  // Estimate the share of pairs inside the support from up to 200 x 200 sampled pairs.
  const int d = static_cast<int>(inputs.cols());
  long long inside = 0, total = 0;
  internal::ForEachSampledPair(n, [&](int a, int b) {
    Eigen::VectorXd xa = inputs.row(a).transpose(), xb = inputs.row(b).transpose();
    inside += kernel.Evaluate(xa.data(), xb.data(), d) != 0.0;
    ++total;
  });
  const double density = static_cast<double>(inside) / std::max<long long>(total, 1);
  return density > options.max_sparse_density ? KernelMatrix::Storage::kDense
                                              : KernelMatrix::Storage::kSparse;
}

MarginalLikelihood::MarginalLikelihood(const Eigen::MatrixXd& inputs,
                                       const Eigen::MatrixXd& outputs, const Kernel& kernel,
                                       Modulation modulation, const LikelihoodOptions& options)
    : outputs_(outputs),
      num_samples_(static_cast<int>(outputs.rows())),
      num_outputs_(static_cast<int>(outputs.cols())),
      modulation_(modulation),
      options_(options),
      matrix_(inputs, ChooseStorage(inputs, kernel, options), options.threads, options.full_scale) {
  // MUMPS only when asked for by name (kAuto never picks it), on the sparse path or as the sparse
  // part of the full-scale model.
  const bool mumps = options.solver == SolverType::kMumps && (is_sparse() || is_full_scale());
  const bool small = inputs.rows() < options.mumps_min_samples;
  if (mumps && !small) {
    std::unique_ptr<Factorization> sparse;
#ifdef LEVGP_HAVE_MUMPS
    sparse = std::make_unique<MumpsCholesky>(options.parallel_analysis
                                                 ? MumpsCholesky::Ordering::kPtScotch
                                                 : MumpsCholesky::Ordering::kMetis);
#endif
    if (sparse && is_full_scale())
      factorization_ = std::make_unique<LowRankUpdatedCholesky>(std::move(sparse));
    else
      factorization_ = std::move(sparse);
  }
  uses_mumps_ = factorization_ != nullptr;
  if (!factorization_) {
    factorization_ = Factorization::Create(is_full_scale() ? SolverType::kFullScale
                                           : is_sparse()   ? SolverType::kCholmod
                                                           : SolverType::kDense);
  }
  factorization_->set_should_stop(options_.should_stop);
  // MUMPS's ranks find K's pattern and compute B for their own rows: B is built here only if a
  // pass that still runs in this process asks for it (the gradients, the set flip gains).
  if (uses_mumps_ && is_sparse()) matrix_.DeferSparseBase();
  SetKernel(kernel, &setup_error_);
  if (setup_error_.empty() && options.solver == SolverType::kMumps &&
      (!HasMumps() || (!uses_mumps_ && !small))) {
    std::string invalid;
    options.IsValid(&invalid);
    setup_error_ = invalid;
  }
  if (is_full_scale() && modulation != Modulation::kSmooth && setup_error_.empty()) {
    // The linear modulation 1 - |g_i - g_j| does not factor into per-sample terms, so M o Q
    // would not stay low rank.
    setup_error_ = "the full-scale approximation needs the smooth modulation";
  }
}

MarginalLikelihood::MarginalLikelihood(const RankSamples& samples, const Kernel& kernel,
                                       Modulation modulation, const LikelihoodOptions& options,
                                       const Eigen::RowVectorXd& output_offset)
    : outputs_(0, std::max(samples.outputs, 0)),
      num_samples_(static_cast<int>(std::min<long long>(samples.n, kMaxSamplesOnRanks))),
      num_outputs_(samples.outputs),
      modulation_(modulation),
      options_(options),
      matrix_(Eigen::MatrixXd(0, std::max(samples.dims, 0)), KernelMatrix::Storage::kSparse,
              options.threads, options.full_scale),
      rank_samples_(samples),
      output_offset_(output_offset.size() == 0 ? Eigen::RowVectorXd::Zero(num_outputs_)
                                               : output_offset) {
#ifdef LEVGP_HAVE_MUMPS
  if (options.solver == SolverType::kMumps) {
    factorization_ = std::make_unique<MumpsCholesky>(options.parallel_analysis
                                                         ? MumpsCholesky::Ordering::kPtScotch
                                                         : MumpsCholesky::Ordering::kMetis);
  }
#endif
  uses_mumps_ = factorization_ != nullptr;
  if (!factorization_) factorization_ = Factorization::Create(SolverType::kCholmod);
  factorization_->set_should_stop(options_.should_stop);
  matrix_.DeferSparseBase();
  std::string invalid;
  if (samples.handle == 0 || samples.n < 1 || samples.dims < 1 || samples.outputs < 1) {
    setup_error_ = "no samples on the ranks (read them with ReadCsvOnRanks)";
  } else if (samples.n > kMaxSamplesOnRanks) {
    setup_error_ = "too many samples (" + std::to_string(samples.n) + ")";
  } else if (!options.IsValid(&invalid)) {
    setup_error_ = invalid;
  } else if (!uses_mumps_) {
    setup_error_ = "samples on the ranks need the mumps solver (LikelihoodOptions::solver)";
  } else if (!kernel.IsCompact()) {
    setup_error_ = "samples on the ranks need a compact (Wendland) kernel";
  } else if (output_offset_.size() != num_outputs_) {
    setup_error_ = "output_offset needs one value per output";
  } else {
    SetKernel(kernel, &setup_error_);
  }
}

const char* MarginalLikelihood::solver_name() const {
  if (uses_mumps_) return is_full_scale() ? "full-scale-mumps" : "mumps";
  return is_full_scale() ? "full-scale" : (is_sparse() ? "cholmod" : "dense");
}

MarginalLikelihood::~MarginalLikelihood() = default;

bool MarginalLikelihood::ProbesInverseDiagonal() const {
  return uses_mumps_ && num_samples() > options_.probed_diagonal_above;
}

const DistanceColouring& MarginalLikelihood::ProbeColouring() const {
  // The colouring depends on the points and the support only: one per radius the fit visits.
  // The full-scale model probes its sparse part, whose support is the taper's.
  const double support =
      is_full_scale() ? matrix_.taper().support_radius() : kernel().support_radius();
  const double distance = options_.probe_distance * support;
  if (!probe_colouring_ || probe_colouring_distance_ != distance) {
    probe_colouring_ = std::make_unique<DistanceColouring>(
        ColourByDistance(ScaledInputs(matrix_.inputs(), kernel()), distance, options_.threads));
    probe_colouring_distance_ = distance;
  }
  return *probe_colouring_;
}

double MarginalLikelihood::OutputVariance() const {
  if (samples_on_ranks()) return levgp::OutputVariance(rank_samples_, output_offset_);
  return levgp::OutputVariance(outputs_);
}

Eigen::VectorXd MarginalLikelihood::SparseDiagonal(const Eigen::VectorXd& leverage) const {
  if (!samples_on_ranks()) return matrix_.SparseDiagonal(modulation_, leverage);
  // B_ii = k(x, x) is the same for every x (a stationary kernel at distance 0), computed as
  // KernelMatrix computes it, so that both paths see the same numbers.
  const int d = rank_samples_.dims;
  const std::vector<double> origin(static_cast<size_t>(d), 0.0);
  const double base = kernel().Evaluate(origin.data(), origin.data(), d);
  const ModulationTable table(modulation_, leverage);
  Eigen::VectorXd diagonal(num_samples());
  for (int i = 0; i < num_samples(); ++i)
    diagonal[i] = table.Value(i, i) * base + kernel().noise_variance();
  return diagonal;
}

bool MarginalLikelihood::ProbesOnRanks() const { return uses_mumps_ && is_sparse() && analysed_; }

bool MarginalLikelihood::ColourRowsOnRanks(std::string* error) const {
  const double distance = options_.probe_distance * kernel().support_radius();
  const long long analyses = factorization_->stats().analyses;
  if (rank_colours_ > 0 && rank_colouring_distance_ == distance &&
      rank_colouring_analyses_ == analyses && rank_colouring_scales_ == kernel().input_scales())
    return true;
  rank_colours_ = 0;
  int colours = 0;
  if (!factorization_->ColourRows(distance, options_.seed, &colours, error)) return false;
  rank_colours_ = colours;
  rank_colouring_distance_ = distance;
  rank_colouring_analyses_ = analyses;
  rank_colouring_scales_ = kernel().input_scales();
  return true;
}

Eigen::VectorXd MarginalLikelihood::InverseDiagonal() const {
  const int n = num_samples();
  if (!ProbesInverseDiagonal()) return factorization_->InverseDiagonal();
  ProbingOptions probing;
  probing.seed = options_.seed;
  Eigen::VectorXd diagonal;
  if (ProbesOnRanks()) {
    // The colouring and the signs are made on the ranks: no process colours all the points.
    std::string error;
    if (!ColourRowsOnRanks(&error)) throw std::runtime_error(error);
    diagonal = factorization_->ProbeDiagonal({}, 0, Eigen::VectorXd(), probing.block,
                                             [this] { return StopRequested(); });
  } else {
    diagonal = ProbedInverseDiagonal(*factorization_, ProbeColouring(), probing,
                                     [this] { return StopRequested(); });
  }
  if (diagonal.size() != n)  // stopped between probe blocks
    return Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  // (K^-1)_ii >= 1 / K_ii (the Schur complement of K_ii is at most K_ii): a floor for the estimate.
  // K_ii = M_ii B_ii + w2 (on MUMPS K was assembled on the ranks, not here); the full-scale K_ii
  // adds the low rank's (M o Q)_ii = |U_i|^2 (M_ii = 1) to the sparse part's.
  if (factorized_leverage_.size() != n) return diagonal;
  const bool low_rank = is_full_scale() && matrix_.low_rank().rows() == n;
  const Eigen::VectorXd sparse_diagonal = SparseDiagonal(factorized_leverage_);
  for (int i = 0; i < n; ++i) {
    const double k_ii =
        sparse_diagonal[i] + (low_rank ? matrix_.low_rank().row(i).squaredNorm() : 0.0);
    diagonal[i] = std::max(diagonal[i], 1.0 / k_ii);
  }
  return diagonal;
}

bool MarginalLikelihood::ConditionOnNeighbours(const NeighbourQuery& query,
                                               NeighbourConditionals* result) const {
  const int n = num_samples();
  const Eigen::MatrixXd& weights = query.weights_are_outputs ? outputs_ : query.weights;
  if (!is_sparse() || static_cast<int>(query.block.size()) != n ||
      static_cast<int>(query.target.size()) != n ||
      (!query.weights_are_outputs && weights.rows() != n))
    return false;
  // The ranks' rows are those of the last analysis; a new pattern is analysed at the next Evaluate.
  if (uses_mumps_ && analysed_ &&
      factorization_->ConditionOnNeighbours(kernel(), query, result, nullptr))
    return true;
  if (samples_on_ranks()) return false;  // the samples are not here
  const int m = static_cast<int>(weights.cols());
  const bool want_explained = query.want_explained || query.leave_out > 0;
  result->mean = Eigen::MatrixXd::Zero(n, m);
  result->prior = Eigen::VectorXd::Zero(n);
  result->explained = Eigen::VectorXd::Zero(want_explained ? n : 0);
  const SparseMatrix full = matrix_.sparse_base().selfadjointView<Eigen::Lower>();
  const RowMajorMatrix& points = matrix_.points();
  const int d = static_cast<int>(points.cols());
  const double noise = kernel().noise_variance();
  int asked = 0;
  for (int k = 0; k < n; ++k) asked += query.target[k] >= 0 ? 1 : 0;
  const int threads = internal::ThreadCount(options_.threads, 2e4 * asked);
  internal::ParallelStop stop([this] { return StopRequested(); });
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    internal::NeighbourScratch scratch;
    std::vector<double> mean(m);
#pragma omp for schedule(dynamic, 16)
    for (int k = 0; k < n; ++k) {
      if (query.target[k] < 0 || stop()) continue;
      const int begin = full.outerIndexPtr()[k], count = full.outerIndexPtr()[k + 1] - begin;
      double prior = 0.0, explained = 0.0;
      internal::ConditionRow(
          kernel(), d, noise, query.leave_out, query.max_given, k, full.innerIndexPtr() + begin,
          full.valuePtr() + begin, count, [&](int j) { return query.block[j] == query.target[k]; },
          [](int j) { return j; }, [&](int j, int o) { return weights(j, o); }, m,
          [&points](int j) { return points.row(j).data(); }, mean.data(), &prior,
          want_explained ? &explained : nullptr, &scratch);
      for (int o = 0; o < m; ++o)
        result->mean(k, o) = query.residual ? outputs_(k, o) - mean[o] : mean[o];
      result->prior[k] = prior;
      if (want_explained) result->explained[k] = explained;
    }
  }
  if (stop.stopped()) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    result->mean.setConstant(nan);
    result->prior.setConstant(nan);
    result->explained.setConstant(nan);
  }
  return true;
}

bool MarginalLikelihood::NeighbourMedians(const NeighbourMedianQuery& query,
                                          Eigen::VectorXd* medians, std::string* error) const {
  if (!uses_mumps_ || !analysed_) {
    if (error) *error = "NeighbourMedians needs the sparse path on MUMPS after an Evaluate";
    return false;
  }
  return factorization_->NeighbourMedians(query, medians, error);
}

const Eigen::MatrixXd& MarginalLikelihood::alpha() const {
  if (!alpha_here_ && alpha_on_ranks_) {
    alpha_ = factorization_->GatherSolution();
    alpha_here_ = true;
  }
  return alpha_;
}

bool MarginalLikelihood::ScoreBlockMoves(const BlockMoveQuery& query, BlockMoves* result,
                                         std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  *result = BlockMoves();
  const int n = num_samples();
  if (!is_sparse()) return fail("ScoreBlockMoves needs the sparse path");
  if (factorized_leverage_.size() != n) return fail("ScoreBlockMoves needs a successful Evaluate");
  if (alpha_on_ranks_) {
    // diag(K^-1) goes where alpha is: probed there, or (few samples) exact here and sent.
    if (ProbesInverseDiagonal()) {
      // The colouring and the signs are made on the ranks too (alpha_on_ranks_ implies them).
      if (!ColourRowsOnRanks(error)) return false;
      if (!factorization_->ProbeDiagonalOnRows(
              {}, 0, Eigen::VectorXd(), ProbingOptions().block, [this] { return StopRequested(); },
              error))
        return false;
    } else if (!factorization_->ShareInverseDiagonal(factorization_->InverseDiagonal(), error)) {
      return false;
    }
    return factorization_->ScoreBlockMoves(query, result, error);
  }
  const Eigen::VectorXd inverse_diagonal = InverseDiagonal();
  const SparseMatrix full = matrix_.sparse_base().selfadjointView<Eigen::Lower>();
  const RowMajorMatrix& points = matrix_.points();
  const int d = static_cast<int>(points.cols());
  const int m = num_outputs();
  const Eigen::MatrixXd& a = alpha();
  const Eigen::VectorXd& g = factorized_leverage_;
  // Row-major copies: ScoreMoveRow reads a row's outputs and alpha as contiguous arrays.
  const RowMajorMatrix y = outputs_;
  const RowMajorMatrix alpha_rows = a;
  auto in_s = [&g](int j) { return g[j] > 0.5; };
  Eigen::VectorXd gain = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  std::vector<char> passed(n, 0);
  const int threads = internal::ThreadCount(options_.threads, 2e4 * n);
  internal::ParallelStop stop([this] { return StopRequested(); });
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    internal::NeighbourScratch scratch;
    std::vector<double> mean(std::max(m, 1));
#pragma omp for schedule(dynamic, 16)
    for (int k = 0; k < n; ++k) {
      if (stop()) continue;
      const int begin = full.outerIndexPtr()[k], count = full.outerIndexPtr()[k + 1] - begin;
      const bool s = in_s(k);
      passed[k] = internal::ScoreMoveRow(
          kernel(), d, k, full.innerIndexPtr() + begin, full.valuePtr() + begin, count,
          [&](int j) { return in_s(j) != s; }, [](int j) { return j; },
          [&](int j, int o) { return a(j, o); }, m,
          [&points](int j) { return points.row(j).data(); }, y.row(k).data(),
          alpha_rows.row(k).data(), inverse_diagonal[k], s ? query.lambda : -query.lambda,
          mean.data(), &scratch, &gain[k]);
    }
  }
  if (stop.stopped()) return fail(kCancelledMessage);
  for (int k = 0; k < n; ++k) {
    result->screened += passed[k];
    if (passed[k] && gain[k] < query.below) result->samples.push_back(k);
  }
  result->gains.resize(static_cast<Eigen::Index>(result->samples.size()));
  for (size_t t = 0; t < result->samples.size(); ++t)
    result->gains[static_cast<Eigen::Index>(t)] = gain[result->samples[t]];
  return true;
}

bool MarginalLikelihood::SetKernel(const Kernel& kernel, std::string* error) {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  std::string invalid;
  if (!kernel.IsValid(static_cast<int>(matrix_.inputs().cols()), &invalid))
    return fail("invalid kernel: " + invalid);
  if (is_sparse() && !kernel.IsCompact())
    return fail("the sparse path needs a compact (Wendland) kernel");
  if (is_full_scale() && kernel.IsCompact())
    return fail(
        "the full-scale approximation needs a non-compact kernel (se); a Wendland kernel "
        "is sparse already (solver cholmod)");
  factorized_leverage_.resize(0);
  try {
    bool pattern_changed = false;
    matrix_.SetKernel(kernel, &pattern_changed);
    if (pattern_changed) analysed_ = false;
    setup_error_.clear();
  } catch (const std::bad_alloc&) {
    return fail("out of memory while building the kernel matrix");
  } catch (const std::exception& e) {
    return fail(std::string("cannot build the kernel matrix: ") + e.what());
  }
  return true;
}

bool MarginalLikelihood::FactorizeAt(const Eigen::VectorXd& leverage, double* jitter,
                                     std::string* error) {
  if (is_dense()) {
    Eigen::MatrixXd K;
    matrix_.AssembleDense(modulation_, leverage, &K);
    return FactorizeDenseWithJitter(static_cast<DenseCholesky*>(factorization_.get()), &K, jitter,
                                    error);
  }
  if (uses_mumps_ && is_sparse()) {
    // K is assembled on the MPI ranks from the points: this process sends leverages, not K.
    if (!analysed_) {
      outputs_on_ranks_ = false;
      const bool analysed =
          samples_on_ranks() ? factorization_->AnalyseKernelOnRanks(kernel(), rank_samples_, error)
                             : factorization_->AnalyseKernel(kernel(), matrix_.inputs(), error);
      if (!analysed) return false;
      analysed_ = true;
    }
    // FactorizeWithJitter's scale: the mean of K's diagonal, summed in its order.
    const Eigen::VectorXd diagonal = SparseDiagonal(leverage);
    const int n = num_samples();
    double mean_diagonal = 0.0;
    for (int j = 0; j < n; ++j) mean_diagonal += diagonal[j];
    mean_diagonal = n > 0 ? std::abs(mean_diagonal) / n : 1.0;
    return RetryWithJitter(
        mean_diagonal,
        [&](double added, std::string* attempt_error) {
          return factorization_->FactorizeKernel(kernel(), modulation_, leverage, added,
                                                 attempt_error);
        },
        jitter, error);
  }
  matrix_.AssembleSparse(modulation_, leverage, &sparse_K_);
  if (!analysed_) {
    if (!factorization_->AnalysePattern(sparse_K_, error)) return false;
    analysed_ = true;
  }
  if (!FactorizeWithJitter(factorization_.get(), sparse_K_, jitter, error)) return false;
  if (!is_full_scale()) return true;
  // M o Q = [qU, pU][qU, pU]^T. At binary leverages every sample is in one half only, and the
  // sparse part couples no two samples of different halves (M = 0 there).
  std::vector<Eigen::VectorXd> weights(2);
  bool binary = true;
  ModulationHalves(leverage, &weights[0], &weights[1], &binary);
  return static_cast<LowRankUpdatedCholesky*>(factorization_.get())
      ->SetLowRank(matrix_.low_rank(), weights, binary, error);
}

bool MarginalLikelihood::Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                                  bool want_hyper_gradient, LikelihoodEvaluation* result,
                                  std::string* error) {
  const int n = num_samples();
  if (leverage.size() != n) {
    if (error) {
      *error = "leverage has " + std::to_string(leverage.size()) + " entries for " +
               std::to_string(n) + " samples";
    }
    return false;
  }
  if (!leverage.allFinite()) {
    if (error) *error = "leverage contains a non-finite value";
    return false;
  }
  if (!setup_error_.empty()) {
    if (error) *error = setup_error_;
    return false;
  }
  ++evaluations_;
  *result = LikelihoodEvaluation();
  // Exception firewall: bad_alloc (or anything a factorisation throws) becomes a failed evaluation.
  try {
    return EvaluateUnguarded(leverage, want_leverage_gradient, want_hyper_gradient, result, error);
  } catch (const std::bad_alloc&) {
    factorized_leverage_.resize(0);
    if (error) *error = "out of memory while evaluating the likelihood";
  } catch (const std::exception& e) {
    factorized_leverage_.resize(0);
    if (error) *error = std::string("likelihood evaluation failed: ") + e.what();
  }
  return false;
}

bool MarginalLikelihood::StopRequested() const {
  return internal::AsksToStop(options_.should_stop);
}

void MarginalLikelihood::set_should_stop(std::function<bool()> should_stop) {
  options_.should_stop = should_stop;
  factorization_->set_should_stop(std::move(should_stop));
}

bool MarginalLikelihood::EvaluateUnguarded(const Eigen::VectorXd& leverage,
                                           bool want_leverage_gradient, bool want_hyper_gradient,
                                           LikelihoodEvaluation* result, std::string* error) {
  const int n = num_samples();
  // A factorisation is the unit of work nobody can interrupt (LAPACK and CHOLMOD have no hook),
  // so a stop request is honoured before one starts and before the gradients, which cost as much
  // again (K^-1 or the selected inversion).
  auto cancelled = [&] {
    if (!StopRequested()) return false;
    if (error) *error = kCancelledMessage;
    return true;
  };
  if (cancelled()) return false;
  // A value-only evaluation followed by a gradient at the same point (as PLM's line search does)
  // reuses the factorisation.
  const bool cached = factorized_leverage_.size() == n && factorized_leverage_ == leverage;
  if (cached) {
    result->jitter = factorized_jitter_;
  } else {
    factorized_leverage_.resize(0);
    alpha_here_ = alpha_on_ranks_ = false;
    if (!FactorizeAt(leverage, &result->jitter, error)) return false;
    if (uses_mumps_ && is_sparse()) {
      // K was assembled on the ranks: Y and alpha stay there too (alpha() gathers on demand).
      if (!outputs_on_ranks_ &&
          !(samples_on_ranks() ? factorization_->ShareOutputsOnRanks(output_offset_, error)
                               : factorization_->ShareOutputs(outputs_, error)))
        return false;
      outputs_on_ranks_ = true;
      if (!factorization_->SolveSharedOutputs(&data_fit_, error)) return false;
      alpha_on_ranks_ = true;
    } else {
      alpha_ = factorization_->Solve(outputs_);
      alpha_here_ = true;
    }
    factorized_leverage_ = leverage;
    factorized_jitter_ = result->jitter;
  }
  const double m = num_outputs();
  const double data_fit = alpha_on_ranks_ ? data_fit_ : (outputs_.array() * alpha_.array()).sum();
  result->log_marginal_likelihood =
      -0.5 * data_fit - 0.5 * m * factorization_->LogDeterminant() - 0.5 * n * m * kLog2Pi;
  if (!std::isfinite(result->log_marginal_likelihood)) {
    if (error) *error = "log marginal likelihood is not finite";
    return false;
  }
  if (!want_leverage_gradient && !want_hyper_gradient) return true;
  if (cancelled()) return false;
  if (is_full_scale()) {
    if (want_hyper_gradient) {
      if (error) {
        *error =
            "hyperparameter gradients of the full-scale model are not available: its "
            "hyperparameters are fitted by the exact GP on a subsample "
            "(hyperparameter_subsample)";
      }
      return false;
    }
    ExactGradients(leverage, true, false, result);
    if (cancelled()) return false;  // the selected inversion may have stopped half-way
    FullScaleLowRankGradient(leverage, &result->leverage_gradient);
    return !cancelled();
  }
  if (samples_on_ranks() && options_.gradient != GradientMethod::kStochastic) {
    // ICNTL(30) returns the inverse's entries on rank 0 only, and B would have to come here.
    if (error) {
      *error =
          "exact gradients need the samples in this process; with the samples on the ranks use "
          "the stochastic gradient (GradientMethod::kStochastic, --gradient stochastic)";
    }
    return false;
  }
  if (options_.gradient == GradientMethod::kStochastic) {
    if (!StochasticGradients(leverage, want_leverage_gradient, want_hyper_gradient, result, error))
      return false;
  } else {
    ExactGradients(leverage, want_leverage_gradient, want_hyper_gradient, result);
  }
  return !cancelled();
}

namespace {

// Calls visit(part, i, j, k, b, dM_i, dM_j, mod, base_gradient) for every stored entry (i >= j) of
// the lower triangle of K: k is the storage index on the sparse path, b = B_ij, dM_i = dM(g_i,
// g_j)/dg_i, mod = M(g_i, g_j), base_gradient = dB_ij/dlog(theta) (hyperparameters without the
// noise; only filled when asked, since it costs a kernel evaluation per entry and storing it would
// cost one more copy of K per hyperparameter).
//
// Determinism: the columns are cut into `parts` contiguous ranges of about equal work, and each
// range is visited in order by one thread; visitors accumulate into per-part storage, which the
// caller adds up in part order. The cut depends on n and the pattern only, never on the number of
// threads, so results are bit-identical for any thread count (threads beyond `parts` idle).
template <typename Visitor>
void ForEachEntry(const KernelMatrix& matrix, Modulation modulation,
                  const Eigen::VectorXd& leverage, bool want_base_gradient, int threads, int parts,
                  const Visitor& visit) {
  const int n = matrix.rows();
  const int d = static_cast<int>(matrix.inputs().cols());
  const Kernel& kernel = matrix.kernel();
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> points =
      matrix.inputs();
  const bool sparse = matrix.storage() != KernelMatrix::Storage::kDense;
  const int* outer = sparse ? matrix.sparse_base().outerIndexPtr() : nullptr;
  const int* inner = sparse ? matrix.sparse_base().innerIndexPtr() : nullptr;
  const double* base = sparse ? matrix.sparse_base().valuePtr() : nullptr;
  const ModulationTable table(modulation, leverage);
  // Column ranges [cut[p], cut[p + 1]) of about equal entry counts (column j holds n - j entries
  // when dense, outer[j + 1] - outer[j] when sparse).
  std::vector<int> cut(parts + 1, n);
  cut[0] = 0;
  {
    const double total = sparse ? static_cast<double>(outer[n]) : 0.5 * n * (n + 1.0);
    double done = 0.0;
    int p = 1;
    for (int j = 0; j < n && p < parts; ++j) {
      done += sparse ? outer[j + 1] - outer[j] : n - j;
      while (p < parts && done >= total * p / parts) cut[p++] = j + 1;
    }
  }
#pragma omp parallel for schedule(static, 1) num_threads(threads) if (threads > 1)
  for (int p = 0; p < parts; ++p) {
    std::vector<double> base_gradient(kernel.NumHyperparameters() - 1, 0.0);
    for (int j = cut[p]; j < cut[p + 1]; ++j) {
      const int begin = sparse ? outer[j] : j;
      const int end = sparse ? outer[j + 1] : n;
      for (int k = begin; k < end; ++k) {
        const int i = sparse ? inner[k] : k;
        const double b = sparse ? base[k] : matrix.dense_base()(i, j);
        if (want_base_gradient)
          kernel.GradientGivenValue(points.row(i).data(), points.row(j).data(), d, b,
                                    base_gradient.data());
        visit(p, i, j, k, b, table.Derivative(i, j), table.Derivative(j, i), table.Value(i, j),
              base_gradient.data());
      }
    }
  }
}

}  // namespace

void MarginalLikelihood::ExactGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                        bool want_hyper, LikelihoodEvaluation* result) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // dL/dtheta = sum_ij W_ij dK_ij/dtheta with W = 1/2 alpha alpha^T - m/2 K^-1, needed only where B
  // is non-zero. Leverage (Eq. 8): dK_ij/dg_i = dM_i B_ij, so entry (i, j), i != j, feeds g_i and
  // g_j, twice each because W is symmetric.
  const int n = num_samples();
  const double m = num_outputs();
  const int num_hyper = kernel().NumHyperparameters();
  const int threads = internal::ThreadCount(
      options_.threads, (want_hyper ? 50.0 : 10.0) * matrix_.NonZeros() * num_outputs());
  Eigen::MatrixXd inverse_dense;
  SparseMatrix inverse_subset;
  if (!is_dense()) {
    inverse_subset = factorization_->SparseInverseSubset();
  } else {
    inverse_dense = static_cast<const DenseCholesky&>(*factorization_).Inverse();
  }
  const double* inverse_values = is_dense() ? nullptr : inverse_subset.valuePtr();
  const int parts = kExactGradientParts;
  Eigen::MatrixXd leverage_parts = Eigen::MatrixXd::Zero(want_leverage ? n : 0, parts);
  Eigen::MatrixXd hyper_parts = Eigen::MatrixXd::Zero(num_hyper, parts);
  const double noise = kernel().noise_variance();
  ForEachEntry(matrix_, modulation_, leverage, want_hyper, threads, parts,
               [&](int t, int i, int j, int k, double b, double dmi, double dmj, double mod,
                   const double* base_gradient) {
                 const double inverse = inverse_values ? inverse_values[k] : inverse_dense(i, j);
                 const double w = 0.5 * alpha.row(i).dot(alpha.row(j)) - 0.5 * m * inverse;
                 if (want_leverage && i != j) {
                   leverage_parts(i, t) += 2.0 * w * dmi * b;
                   leverage_parts(j, t) += 2.0 * w * dmj * b;
                 }
                 if (want_hyper) {
                   const double multiplicity = i == j ? 1.0 : 2.0;
                   for (int h = 0; h + 1 < num_hyper; ++h)
                     hyper_parts(h, t) += multiplicity * w * mod * base_gradient[h];
                   if (i == j) hyper_parts(num_hyper - 1, t) += w * noise;
                 }
               });
  if (want_leverage) result->leverage_gradient = leverage_parts.rowwise().sum();
  if (want_hyper) result->log_hyper_gradient = hyper_parts.rowwise().sum();
}

bool MarginalLikelihood::StochasticGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                             bool want_hyper, LikelihoodEvaluation* result,
                                             std::string* error) const {
  if (alpha_on_ranks_) {
    // K and alpha live on the MUMPS ranks: so do the probes and the passes over K's entries.
    StochasticGradientQuery query;
    query.probes = options_.probes;
    query.seed = options_.seed;
    query.evaluation = evaluations_;
    query.leverage = want_leverage;
    query.hyper = want_hyper;
    StochasticGradient gradient;
    if (!factorization_->StochasticGradientOnRows(query, &gradient, error)) return false;
    result->leverage_gradient = std::move(gradient.leverage);
    result->leverage_gradient_stderr = std::move(gradient.leverage_stderr);
    result->log_hyper_gradient = std::move(gradient.log_hyper);
    result->log_hyper_gradient_stderr = std::move(gradient.log_hyper_stderr);
    return true;
  }
  const Eigen::MatrixXd& alpha = this->alpha();
  // Hutchinson: tr(K^-1 dK) = E[u^T dK z], u = K^-1 z, z Rademacher; all probes are solved in one
  // block. Probe p gives, for entry (i, j), the symmetric weight (u_i z_j + u_j z_i)/2 in place of
  // (K^-1)_ij. The data term (alpha) is exact; only the trace term varies over probes, so the
  // standard error is that of the trace samples.
  const int n = num_samples();
  const int probes = options_.probes;
  const double m = num_outputs();
  const int num_hyper = kernel().NumHyperparameters();
  const int threads = internal::ThreadCount(
      options_.threads, (want_hyper ? 50.0 : 10.0) * matrix_.NonZeros() * probes);
  // Probes along rows, so that the probe loop of one entry reads contiguous memory.
  const Eigen::MatrixXd z_columns = RademacherProbes(n, probes, options_.seed, evaluations_);
  const Eigen::MatrixXd u = factorization_->Solve(z_columns).transpose();  // probes x n
  const Eigen::MatrixXd z = z_columns.transpose();
  const int parts = kStochasticGradientParts;
  std::vector<Eigen::MatrixXd> trace_parts(parts);        // per part: probes x n (leverage)
  std::vector<Eigen::MatrixXd> hyper_trace_parts(parts);  // per part: probes x num_hyper
  for (int t = 0; t < parts; ++t) {
    trace_parts[t] = Eigen::MatrixXd::Zero(probes, want_leverage ? n : 0);
    hyper_trace_parts[t] = Eigen::MatrixXd::Zero(probes, num_hyper);
  }
  Eigen::MatrixXd leverage_data = Eigen::MatrixXd::Zero(want_leverage ? n : 0, parts);
  Eigen::MatrixXd hyper_data = Eigen::MatrixXd::Zero(num_hyper, parts);
  const double noise = kernel().noise_variance();
  ForEachEntry(matrix_, modulation_, leverage, want_hyper, threads, parts,
               [&](int t, int i, int j, int, double b, double dmi, double dmj, double mod,
                   const double* base_gradient) {
                 const double w = 0.5 * alpha.row(i).dot(alpha.row(j));
                 // q_p = (u_i z_j + u_j z_i)/2 for every probe.
                 const Eigen::VectorXd q =
                     0.5 * (u.col(i).cwiseProduct(z.col(j)) + u.col(j).cwiseProduct(z.col(i)));
                 if (want_leverage && i != j) {
                   leverage_data(i, t) += 2.0 * w * dmi * b;
                   leverage_data(j, t) += 2.0 * w * dmj * b;
                   trace_parts[t].col(i) += (2.0 * dmi * b) * q;
                   trace_parts[t].col(j) += (2.0 * dmj * b) * q;
                 }
                 if (want_hyper) {
                   const double multiplicity = i == j ? 1.0 : 2.0;
                   for (int h = 0; h + 1 < num_hyper; ++h) {
                     const double dk = multiplicity * mod * base_gradient[h];
                     hyper_data(h, t) += w * dk;
                     hyper_trace_parts[t].col(h) += dk * q;
                   }
                   if (i == j) {
                     hyper_data(num_hyper - 1, t) += w * noise;
                     hyper_trace_parts[t].col(num_hyper - 1) += noise * q;
                   }
                 }
               });
  // gradient = data - m/2 trace; per-probe samples of the trace give the standard error.
  auto finish = [&](const Eigen::MatrixXd& data, const std::vector<Eigen::MatrixXd>& parts,
                    Eigen::VectorXd* mean, Eigen::VectorXd* stderr_out) {
    Eigen::MatrixXd samples = parts[0];
    for (size_t t = 1; t < parts.size(); ++t) samples += parts[t];
    const Eigen::RowVectorXd trace_mean = samples.colwise().mean();
    const Eigen::MatrixXd centred = samples.rowwise() - trace_mean;
    const Eigen::VectorXd trace_stderr =
        (centred.array().square().colwise().sum() / ((probes - 1.0) * probes)).sqrt().transpose();
    *mean = data.rowwise().sum() - 0.5 * m * trace_mean.transpose();
    *stderr_out = 0.5 * m * trace_stderr;
  };
  if (want_leverage)
    finish(leverage_data, trace_parts, &result->leverage_gradient,
           &result->leverage_gradient_stderr);
  if (want_hyper)
    finish(hyper_data, hyper_trace_parts, &result->log_hyper_gradient,
           &result->log_hyper_gradient_stderr);
  return true;
}

void MarginalLikelihood::FullScaleLowRankGradient(const Eigen::VectorXd& leverage,
                                                  Eigen::VectorXd* leverage_gradient) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // The low-rank part of Eq. (8): with Wt = 1/2 alpha alpha^T - m/2 K^-1 and
  // dM_kj/dg_k = (pi/2)(q_k p_j - p_k q_j),
  //   2 sum_j Wt_kj dM_kj Q_kj = pi [q_k U_k . (Wt pU)_k - p_k U_k . (Wt qU)_k],
  // Wt pU = 1/2 alpha (alpha^T pU) - m/2 K^-1 pU, from K^-1 [qU, pU] of the factorisation.
  const RowMajorMatrix& U = matrix_.low_rank();
  const double m = num_outputs();
  Eigen::VectorXd q, p;
  bool binary = true;
  ModulationHalves(leverage, &q, &p, &binary);
  const std::vector<Eigen::MatrixXd> solved =
      static_cast<const LowRankUpdatedCholesky&>(*factorization_).InverseTimesBlocks();
  auto weighted = [&](const Eigen::VectorXd& w, const Eigen::MatrixXd& inverse_times) {
    Eigen::MatrixXd e = 0.5 * alpha * (alpha.transpose() * (w.asDiagonal() * U));
    if (inverse_times.size() != 0) e -= 0.5 * m * inverse_times;
    return Eigen::VectorXd((U.array() * e.array()).rowwise().sum());
  };
  const Eigen::VectorXd with_p = weighted(p, solved[1]);
  const Eigen::VectorXd with_q = weighted(q, solved[0]);
  *leverage_gradient += M_PI * (q.cwiseProduct(with_p) - p.cwiseProduct(with_q));
}

bool MarginalLikelihood::FullScalePredict(const Eigen::MatrixXd& test, Eigen::MatrixXd* mean,
                                          Eigen::VectorXd* variance, std::string* error,
                                          double exact_budget) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // Test points have g = 1, so M(1, g_j) = p_j and k_t = pU u_t + rho_t with rho_t the tapered
  // residual cross times p. Mean k_t^T alpha. Variance
  //   B_tt - k_t^T K^-1 k_t = B_tt - u^T H u - 2 rho^T Y u - rho^T A^-1 rho + |V^T rho|^2,
  // H = (pU)^T Y (from the capacitance alone), Y = K^-1 pU, K^-1 = A^-1 - V V^T.
  if (!is_full_scale() || factorized_leverage_.size() != num_samples()) {
    if (error) *error = "FullScalePredict needs a factorised full-scale model";
    return false;
  }
  const auto& factorization = static_cast<const LowRankUpdatedCholesky&>(*factorization_);
  const RowMajorMatrix& U = matrix_.low_rank();
  const int d = static_cast<int>(test.cols());
  Eigen::VectorXd q, p;
  bool binary = true;
  ModulationHalves(factorized_leverage_, &q, &p, &binary);
  // (pU)^T alpha without forming pU (n x m).
  const Eigen::MatrixXd projected_alpha =
      U.transpose() * (p.asDiagonal() * alpha).eval();  // m x outputs
  RowMajorMatrix Y_rows;                                // the sparse rho^T Y reads rows
  Eigen::MatrixXd H;
  if (variance) {
    Y_rows = factorization.InverseTimesBlock(1);
    if (Y_rows.size() != 0) H = factorization.BlockQuadratic(1);
  }
  const int q_test = static_cast<int>(test.rows());
  // About ten seconds of solves on two cores; beyond, the local term (never below the exact one).
  const bool exact_sparse_term =
      static_cast<double>(q_test) * static_cast<double>(factorization.stats().nnz_factor) <=
      exact_budget;
  mean->resize(q_test, num_outputs());
  if (variance) variance->resize(q_test);
  // Batches of nearby test points gather few rows of alpha, Y and V (n x m each), and gather them
  // again from the cache; one k-d tree of the training inputs serves every batch.
  const std::vector<int> order = SpatialOrder(test);
  const RadiusSearch search = matrix_.TaperSearch();
  const int threads = internal::ThreadCount(options_.threads, 1e9);
  constexpr int kBatch = 512;
  for (int begin = 0; begin < q_test; begin += kBatch) {
    if (StopRequested()) {
      if (error) *error = kCancelledMessage;
      return false;
    }
    const int count = std::min(kBatch, q_test - begin);
    RowMajorMatrix points(count, d);
    for (int c = 0; c < count; ++c) points.row(c) = test.row(order[begin + c]);
    Eigen::MatrixXd u;
    SparseMatrix rho;
    matrix_.FullScaleCross(Eigen::MatrixXd(points), &u, &rho, &search);
    rho = p.asDiagonal() * rho;
    const Eigen::MatrixXd batch_mean = u.transpose() * projected_alpha + rho.transpose() * alpha;
    for (int c = 0; c < count; ++c) mean->row(order[begin + c]) = batch_mean.row(c);
    if (!variance) continue;
    // rho has a taper's worth of non-zeros per column: every product with it stays sparse except
    // the solve with A.
    Eigen::VectorXd sparse_term(count);
    if (exact_sparse_term) {
      const Eigen::MatrixXd solved = factorization.SolveSparsePart(Eigen::MatrixXd(rho));
      for (int c = 0; c < count; ++c) {
        double sum = 0.0;
        for (SparseMatrix::InnerIterator it(rho, c); it; ++it)
          sum += it.value() * solved(it.row(), c);
        sparse_term[c] = sum;
      }
    } else {
      LocalSparseTerm(rho, &sparse_term);
    }
    const Eigen::VectorXd correction = factorization.CorrectionQuadratic(rho);
    // u^T H u + 2 rho^T Y u, the low-rank part's share; rho^T Y one gathered row at a time.
    Eigen::VectorXd low_rank_term = Eigen::VectorXd::Zero(count);
    if (H.size() != 0) {
      Eigen::MatrixXd H_u(H.rows(), count);
      internal::Gemm(false, false, 1.0, H, u, 0.0, &H_u);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
      for (int c = 0; c < count; ++c) {
        Eigen::RowVectorXd rho_t_Y = Eigen::RowVectorXd::Zero(Y_rows.cols());
        for (SparseMatrix::InnerIterator it(rho, c); it; ++it)
          rho_t_Y.noalias() += it.value() * Y_rows.row(it.row());
        low_rank_term[c] = u.col(c).dot(H_u.col(c)) + 2.0 * rho_t_Y.dot(u.col(c));
      }
    }
    for (int c = 0; c < count; ++c) {
      const double explained = sparse_term[c] - correction[c] + low_rank_term[c];
      const double prior = kernel().Evaluate(points.row(c).data(), points.row(c).data(), d);
      (*variance)[order[begin + c]] = std::max(0.0, prior - explained);
    }
  }
  return true;
}

void MarginalLikelihood::LocalSparseTerm(const SparseMatrix& rho, Eigen::VectorXd* term) const {
  // rho_N^T A_NN^-1 rho_N on each column's non-zeros N: (A^-1)_NN >= (A_NN)^-1, so this is never
  // above the exact rho^T A^-1 rho, and the variance it leaves never below the exact one. A is the
  // assembled sparse part (lower triangle), plus the jitter its factorisation needed.
  const SparseMatrix& A = sparse_K_;
  const int* outer = A.outerIndexPtr();
  const int* inner = A.innerIndexPtr();
  const double* stored = A.valuePtr();
  const int count = static_cast<int>(rho.cols());
  term->resize(count);
#pragma omp parallel for schedule(dynamic, 16) \
    num_threads(internal::ThreadCount(options_.threads, 1e9))
  for (int c = 0; c < count; ++c) {
    std::vector<int> rows;
    std::vector<double> values;
    for (SparseMatrix::InnerIterator it(rho, c); it; ++it) {
      rows.push_back(static_cast<int>(it.row()));
      values.push_back(it.value());
    }
    const int s = static_cast<int>(rows.size());
    if (s == 0) {
      (*term)[c] = 0.0;
      continue;
    }
    // Column rows[b] of the lower triangle against rows[b..]: both sorted, so one merge.
    Eigen::MatrixXd local = Eigen::MatrixXd::Zero(s, s);
    for (int b = 0; b < s; ++b) {
      int k = outer[rows[b]];
      const int end = outer[rows[b] + 1];
      for (int a = b; a < s && k < end; ++a) {
        while (k < end && inner[k] < rows[a]) ++k;
        if (k < end && inner[k] == rows[a]) local(a, b) = local(b, a) = stored[k];
      }
      local(b, b) += factorized_jitter_;
    }
    const Eigen::Map<const Eigen::VectorXd> r(values.data(), s);
    (*term)[c] = r.dot(Eigen::LLT<Eigen::MatrixXd>(local).solve(r));
  }
}

}  // namespace levgp
