// Which storage a likelihood fit takes and how much memory it will need, both decided before any
// matrix is built, and the refusal of a problem that would not fit (docs/reliability.md derives
// the estimate).
#ifndef LEVGP_LIKELIHOOD_MEMORY_ESTIMATE_H_
#define LEVGP_LIKELIHOOD_MEMORY_ESTIMATE_H_

#include <Eigen/Core>
#include <string>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/likelihood/likelihood_options.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {

/// Chooses the storage for kAuto (see LikelihoodOptions) without building K: compact kernels are
/// sparse when n >= dense_below and the expected pattern density (from a sample of points) is low.
LEVGP_EXPORT KernelMatrix::Storage ChooseStorage(const Eigen::MatrixXd& inputs,
                                                 const Kernel& kernel,
                                                 const LikelihoodOptions& options);

/// Share of the physical memory that max_memory_bytes = 0 allows.
inline constexpr double kDefaultMemoryShare = 0.75;
/// Physical memory of the machine in bytes (sysconf), or 0 when unknown.
LEVGP_EXPORT double PhysicalMemoryBytes();

/// Peak memory a MarginalLikelihood fit with these inputs, m outputs and kernel needs, in bytes,
/// estimated without building K (docs/reliability.md derives it). Dense: 4 n^2 doubles
/// (base kernel matrix, assembled K, its Cholesky factor, K^-1 for the gradient) plus O(n (d + m)).
/// Sparse: the pattern's non-zeros from the exact neighbour counts of up to 256 samples (a k-d
/// tree), times 4 copies (base, K, inverse subset, CHOLMOD's input) of 12 bytes, plus the factor's
/// fill estimated as nnz(K) times a fill factor of 3 + log2(n) (nested dissection on 2-D-like
/// patterns; from 3-D on the larger of that and 6 (n / neighbours)^((d-2)/d), fitted to 3-D and
/// 4-D factors), plus the dense per-sample arrays and 20 MiB for the program itself.
/// LeveragedGP::Fit asks it at the widest support a hyperparameter fit may reach. *storage
/// (optional) receives the storage used.
LEVGP_EXPORT double EstimateMemoryBytes(const Eigen::MatrixXd& inputs, int num_outputs,
                                        const Kernel& kernel, const LikelihoodOptions& options,
                                        KernelMatrix::Storage* storage = nullptr);
/// The same estimate (the sparse path's, for the problem as a whole) for samples on the MPI
/// ranks (rank 0): the sampled rows are gathered and their neighbours counted on every rank.
LEVGP_EXPORT double EstimateMemoryBytes(const RankSamples& samples, const Kernel& kernel);

/// Refuses a problem whose EstimateMemoryBytes exceeds options.max_memory_bytes (or its default),
/// with a message naming the estimate, the limit and how to raise it. Fast: no matrix is built.
LEVGP_EXPORT bool CheckMemory(const Eigen::MatrixXd& inputs, int num_outputs, const Kernel& kernel,
                              const LikelihoodOptions& options, std::string* error);
/// CheckMemory for samples on the MPI ranks (rank 0): each rank's share of the estimate is the
/// whole over the number of ranks (the factor and the per-sample arrays split between them;
/// rank 0's excess, 0.2-0.3 GB at 10^6, is not counted). It is refused when it exceeds
/// max_memory_bytes (per process), or by default kDefaultMemoryShare of a machine's physical
/// memory over the ranks that share that machine.
LEVGP_EXPORT bool CheckMemory(const RankSamples& samples, const Kernel& kernel,
                              const LikelihoodOptions& options, std::string* error);

/// "1.5 GiB": a byte count for messages.
LEVGP_EXPORT std::string FormatBytes(double bytes);

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_MEMORY_ESTIMATE_H_
