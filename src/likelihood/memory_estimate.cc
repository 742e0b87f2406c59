#include "levgp/likelihood/memory_estimate.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <sstream>
#include <vector>

#include "kernels/sampled_pairs.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/linalg/rank_tasks.h"

namespace levgp {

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

}  // namespace levgp
