// The factorisation contract shared by the dense reference, CHOLMOD, the low-rank update and MUMPS
// (the shape of Eigen's sparse solvers): AnalysePattern once per sparsity pattern, Factorize per
// numeric value, then Solve, LogDeterminant and SparseInverseSubset. What only a solver whose rows
// live on MPI ranks can do is DistributedFactorization's (distributed_factorization.h).
#ifndef LEVGP_LINALG_FACTORIZATION_H_
#define LEVGP_LINALG_FACTORIZATION_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/sparse_matrix.h"

namespace levgp {

class DistributedFactorization;  // distributed_factorization.h

/// Which factorisation a MarginalLikelihood uses.
enum class SolverType {
  kDense,    ///< LAPACK Cholesky on a dense matrix: the reference, and fastest for small n.
  kCholmod,  ///< CHOLMOD supernodal Cholesky on the sparse pattern of a compact kernel.
  kAuto,     ///< Dense for small n or a nearly dense factor, CHOLMOD otherwise.
  /// Full-scale approximation of a non-compact kernel (low rank plus a tapered residual, CHOLMOD
  /// and the Woodbury identity; kernel_matrix.h).
  kFullScale,
  /// MUMPS on the sparse pattern of a compact kernel, over the ranks of an MpiSession (built with
  /// LEVGP_WITH_MPI; mumps_cholesky.h); for a non-compact kernel, the full-scale model with its
  /// sparse part on MUMPS (MarginalLikelihood). Only when asked for: kAuto never picks it.
  kMumps,
  /// The nearest-neighbour (Vecchia) likelihood and kriging (vecchia_likelihood.h): no global
  /// factorisation, every sample conditioned on its nearest predecessors. Only when asked for.
  kVecchia,
};
LEVGP_EXPORT const char* ToString(SolverType type);
/// Accepts "dense", "cholmod", "auto", "full-scale", "mumps", "vecchia".
LEVGP_EXPORT bool FromString(const std::string& text, SolverType* type);

/// What a factorisation did, for Summaries and benchmarks.
struct LEVGP_EXPORT FactorizationStats {
  std::string ordering = "none";  ///< Fill-reducing ordering chosen by the analysis.
  long long nnz_factor = 0;       ///< Non-zeros of the Cholesky factor L.
  double flops = 0.0;             ///< Floating-point operations of one numeric factorisation.
  /// Order of the largest frontal matrix (MUMPS's INFOG(11): the top separator with its border);
  /// 0 where the solver does not say.
  long long largest_front = 0;
  int analyses = 0;        ///< Symbolic analyses done so far.
  int factorizations = 0;  ///< Numeric factorisations done so far.
  /// Independent subtrees of the elimination tree the last sparse selected inversion spread over
  /// the threads (0: it ran serially).
  int inversion_subtrees = 0;
};

/// A Cholesky factorisation of a symmetric positive definite K given by its lower triangle.
class LEVGP_EXPORT Factorization {
 public:
  virtual ~Factorization() = default;

  /// Symbolic analysis (ordering, elimination tree, supernodes) of the pattern of `lower`.
  virtual bool AnalysePattern(const SparseMatrix& lower, std::string* error) = 0;
  /// Deprecated spelling of AnalysePattern (callers only: an override must use the new name).
  [[deprecated("use AnalysePattern")]] bool AnalyzePattern(const SparseMatrix& lower,
                                                           std::string* error) {
    return AnalysePattern(lower, error);
  }
  /// Numeric factorisation of `lower`, whose pattern must be the analysed one. On a matrix that is
  /// not positive definite returns false and names the failing column in *error.
  virtual bool Factorize(const SparseMatrix& lower, std::string* error) = 0;
  /// Solves K X = rhs for every column of rhs.
  virtual Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const = 0;
  /// log det K from the factor.
  virtual double LogDeterminant() const = 0;
  /// K^-1 restricted to the pattern of the analysed lower triangle: same outer/inner index arrays
  /// as the matrix given to Factorize, values replaced by those of K^-1.
  virtual SparseMatrix SparseInverseSubset() const = 0;
  /// diag(K^-1) (leave-one-out residuals need it); from the sparse inverse subset by default.
  virtual Eigen::VectorXd InverseDiagonal() const { return SparseInverseSubset().diagonal(); }
  /// The solves of probing (likelihood/probed_diagonal.h). For each block of `block` colours
  /// first, first + 1, ...: solves K Z = P, where P(i, colour[i] - first) = sign[i] for the rows
  /// of those colours, and keeps d_i = sign[i] Z(i, colour[i] - first). Returns d for every row;
  /// empty when should_stop (if set) asks to stop between blocks. The default solves each n x block
  /// P here; MumpsCholesky keeps P and Z distributed over its ranks, since at 10^8 samples three
  /// such blocks on one rank would take 150 GB (docs/scale_out.md).
  virtual Eigen::VectorXd ProbeDiagonal(const std::vector<int>& colour, int colours,
                                        const Eigen::VectorXd& sign, int block,
                                        const std::function<bool()>& should_stop) const;
  virtual const FactorizationStats& stats() const = 0;

  /// The services of a factorisation whose rows of K live on MPI ranks (MumpsCholesky), or
  /// nullptr: a factorisation in this process is given K itself and leaves the rest to its caller.
  virtual DistributedFactorization* distributed() { return nullptr; }
  virtual const DistributedFactorization* distributed() const { return nullptr; }

  /// Polled between the independent pieces of long operations (the selected inversion's subtrees
  /// and separators), so that a cancelled fit does not wait for a whole sparse inversion (tens of
  /// seconds at 10^5 samples). When it returns true (or throws) the operation stops early and its
  /// result is NaN. Called only from the thread that called the operation; empty: never stops.
  virtual void set_should_stop(std::function<bool()> should_stop) {
    should_stop_ = std::move(should_stop);
  }

  /// kAuto is resolved by the caller; asking for it here returns the dense reference. kMumps in a
  /// build without MUMPS (HasMumps() false) returns nullptr.
  static std::unique_ptr<Factorization> Create(SolverType type);

 protected:
  /// should_stop's answer; false when none is set. Never throws.
  bool StopRequested() const;

 private:
  std::function<bool()> should_stop_;
};

/// Factorises lower; when that fails for lack of positive definiteness, retries with a jitter added
/// to the diagonal, starting at 1e-10 times the mean diagonal and growing tenfold up to 1e-4 times
/// it (seven tries). *jitter receives the jitter that succeeded (0 if none was needed). The jitter
/// keeps the pattern, so the analysis stays valid.
LEVGP_EXPORT bool FactorizeWithJitter(Factorization* factorization, const SparseMatrix& lower,
                                      double* jitter, std::string* error);

/// The jitter policy of FactorizeWithJitter for any storage: factorize(added, error) factorises the
/// matrix with `added` on its diagonal; it is called with 0, then with 1e-10 ... 1e-4 times
/// mean_diagonal until it succeeds.
LEVGP_EXPORT bool RetryWithJitter(
    double mean_diagonal, const std::function<bool(double added, std::string* error)>& factorize,
    double* jitter, std::string* error);

}  // namespace levgp

#endif  // LEVGP_LINALG_FACTORIZATION_H_
