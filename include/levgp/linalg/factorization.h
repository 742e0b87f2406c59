// The factorisation contract shared by the dense reference and CHOLMOD (the shape of Eigen's sparse
// solvers): AnalysePattern once per sparsity pattern, Factorize per numeric value, then Solve,
// LogDeterminant and SparseInverseSubset.
#ifndef LEVGP_LINALG_FACTORIZATION_H_
#define LEVGP_LINALG_FACTORIZATION_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/sparse_matrix.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {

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

/// What to ask of each sample's neighbours in the pattern of B (Factorization::
/// ConditionOnNeighbours): the sparse path's local predictive of the flip search and the robust
/// start. Conditioning on neighbours alone (B_kj = 0 beyond the support) never gives less than the
/// exact predictive variance and costs a small dense solve per row instead of solves with the
/// factor.
struct LEVGP_EXPORT NeighbourQuery {
  std::vector<signed char> block;  ///< Per sample: its block, 0 or 1.
  /// Per sample k: the block its conditioning set N_k is drawn from, or -1 (not asked).
  std::vector<signed char> target;
  Eigen::MatrixXd weights;      ///< n x m (m may be 0): what the mean is of.
  bool want_explained = false;  ///< The explained variance (always with leave_out > 0).
  /// 0: N_k = {j != k : B_kj != 0, block[j] == target[k]}, and the mean is sum_{N_k} B_kj
  /// weights_j (with weights = K^-1 Y at binary leverages: the exact mean from the other block).
  /// > 0: of those candidates, the leave_out nearest (largest B_kj, ties to the lower sample) are
  /// left out and N_k is the next max_given (at least one); the mean is the kriging mean
  /// c^T (B_NN + w2 I)^-1 weights_N. A row with fewer than 2 leave_out candidates is NaN.
  int leave_out = 0;
  int max_given = 0;
  /// The weights are the outputs Y the likelihood was given (centred; `weights` left empty), so
  /// that where the samples live on the ranks nobody has to send them.
  bool weights_are_outputs = false;
  /// The mean comes back as the residual y_k - mean_k of those outputs.
  bool residual = false;
};

/// The robust start's local spread asked where the rows live (Factorization::NeighbourMedians):
/// per sample, the upper median of `values` over those of its min(k, n - 1) nearest other
/// samples (Euclidean in the inputs as given, ties to the lower sample) whose flag is set; NaN
/// when fewer than a quarter of them are.
struct LEVGP_EXPORT NeighbourMedianQuery {
  int k = 0;
  Eigen::VectorXd values;          ///< One per sample.
  std::vector<signed char> flags;  ///< One per sample, 0 or 1.
};

/// The answers, one row per sample (0 in the rows not asked for).
struct LEVGP_EXPORT NeighbourConditionals {
  Eigen::MatrixXd mean;   ///< n x m.
  Eigen::VectorXd prior;  ///< B_kk.
  /// c^T (B_NN + w2 I)^-1 c with c = B_{N k}: the variance N_k explains (0 when N_k is empty;
  /// empty unless asked for).
  Eigen::VectorXd explained;
};

/// One round of the flip search asked where the rows of K live (Factorization::ScoreBlockMoves,
/// MarginalLikelihood::ScoreBlockMoves): at the binary leverages of the last factorisation (K
/// block diagonal), the change of F = -L + lambda |{g = 0}| when one sample alone moves to the
/// other block, with its other-block predictive conditioned on its neighbours there, for the
/// samples a cheap bound does not rule out (src/kernels/neighbour_conditional.h: MoveGain).
struct LEVGP_EXPORT BlockMoveQuery {
  double lambda = 0.0;  ///< The l1 weight: a sample leaving S pays it, one returning saves it.
  double below = 0.0;   ///< Only gains below this come back.
};

/// The answer: few samples, whatever n is.
struct LEVGP_EXPORT BlockMoves {
  std::vector<int> samples;  ///< In increasing order.
  Eigen::VectorXd gains;     ///< One per sample: the change of F.
  long long screened = 0;    ///< Samples the bound let through (their gain was computed).
  /// One row per sample, its input as given to the kernel (MumpsCholesky, which has them where
  /// the rows live: the flip search's interaction test then needs no inputs in this process).
  Eigen::MatrixXd coordinates;
};

/// The stochastic gradient asked where the rows of K live (Factorization::StochasticGradientOnRows,
/// MarginalLikelihood's kStochastic gradients on MUMPS): Hutchinson's estimate of the trace terms
/// from `probes` Rademacher probes (src/linalg/probe_signs.h: the signs of (seed, evaluation,
/// probe, sample), the same in every process), the data terms exact from alpha.
struct LEVGP_EXPORT StochasticGradientQuery {
  int probes = 64;  ///< At least 2 (the standard error needs two).
  std::uint64_t seed = 1;
  int evaluation = 0;
  bool leverage = true;  ///< dL/dg, one per sample.
  bool hyper = false;    ///< dL/dlog(theta), one per hyperparameter (the noise last).
};

/// The answer, with the standard error of each entry over the probes.
struct LEVGP_EXPORT StochasticGradient {
  Eigen::VectorXd leverage, leverage_stderr;    ///< n each, when asked.
  Eigen::VectorXd log_hyper, log_hyper_stderr;  ///< NumHyperparameters() each, when asked.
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

  /// Assembly of K where it is factorised (MumpsCholesky: on each MPI rank, from points, so that
  /// neither K's pattern nor its values ever gather in one process). AnalyseKernel analyses the
  /// pattern of the compact `kernel`'s K on the training `points` (n x d, as given to the kernel;
  /// the pairs NeighbourPattern finds in the kernel's scaled inputs); FactorizeKernel then
  /// factorises K_ij = M(g_i, g_j) k(x_i, x_j) + (w2 + added) [i == j] for a kernel of the same
  /// support, bit for bit what KernelMatrix::AssembleSparse plus a diagonal `added` (the jitter)
  /// gives. The default refuses (returns false with a message): a factorisation in this process is
  /// given K itself.
  virtual bool AnalyseKernel(const Kernel& kernel, const Eigen::MatrixXd& points,
                             std::string* error);
  virtual bool FactorizeKernel(const Kernel& kernel, Modulation modulation,
                               const Eigen::VectorXd& leverage, double added, std::string* error);
  /// AnalyseKernel on samples that live on the ranks (rank_samples.h): the points are the ranks'
  /// blocks, so no process is given or gathers them, and their outputs go with them for
  /// ShareOutputsOnRanks. FactorizeKernel and the rest then work as after AnalyseKernel. The
  /// default refuses.
  virtual bool AnalyseKernelOnRanks(const Kernel& kernel, const RankSamples& samples,
                                    std::string* error);
  /// NeighbourQuery answered where the rows of B live (MumpsCholesky: each rank its own rows,
  /// after AnalyseKernel; only n x (m + 2) numbers return to rank 0), under `kernel` (k(x_i, x_j),
  /// noise w2). The default refuses (returns false with a message): a factorisation in this
  /// process leaves it to the caller, which holds B.
  virtual bool ConditionOnNeighbours(const Kernel& kernel, const NeighbourQuery& query,
                                     NeighbourConditionals* result, std::string* error) const;
  /// NeighbourMedianQuery answered where the points live (MumpsCholesky after AnalyseKernel:
  /// each rank finds its own points' nearest exactly, asking only the ranks whose points could be
  /// nearer; n numbers return to rank 0). The default refuses, as ConditionOnNeighbours does.
  virtual bool NeighbourMedians(const NeighbourMedianQuery& query, Eigen::VectorXd* medians,
                                std::string* error) const;

  /// Per-sample state kept where the rows of K live (MumpsCholesky after AnalyseKernel, each rank
  /// its own rows), so that a flip round moves no n-vector through one process: the outputs Y
  /// (ShareOutputs, once per analysis); alpha = K^-1 Y (SolveSharedOutputs, after each
  /// FactorizeKernel; *data_fit = sum Y o alpha); diag(K^-1) (ShareInverseDiagonal from here, or
  /// ProbeDiagonalOnRows, which keeps ProbeDiagonal's estimates there, floored at 1 / K_ii).
  /// ScoreBlockMoves reads them under the kernel and leverages of the last FactorizeKernel.
  /// GatherSolution brings alpha here when a caller needs it. The defaults refuse (false with a
  /// message; GatherSolution: empty): a factorisation in this process leaves this to its caller.
  virtual bool ShareOutputs(const Eigen::MatrixXd& outputs, std::string* error);
  /// ShareOutputs after AnalyseKernelOnRanks: the outputs the rows brought with them, minus
  /// `offset` (one value per output). The default refuses.
  virtual bool ShareOutputsOnRanks(const Eigen::RowVectorXd& offset, std::string* error);
  virtual bool SolveSharedOutputs(double* data_fit, std::string* error);
  virtual Eigen::MatrixXd GatherSolution() const;
  virtual bool ShareInverseDiagonal(const Eigen::VectorXd& diagonal, std::string* error);
  virtual bool ProbeDiagonalOnRows(const std::vector<int>& colour, int colours,
                                   const Eigen::VectorXd& sign, int block,
                                   const std::function<bool()>& should_stop, std::string* error);
  /// The probes' colouring made where the rows live (likelihood/probed_diagonal.h): rows closer
  /// than `distance` in the kernel's scaled coordinates never share a colour, each row's sign is
  /// RowSign(seed, row) (src/linalg/probe_signs.h). ProbeDiagonal and ProbeDiagonalOnRows given
  /// no colours and no signs then use it (and its number of colours), until the next analysis.
  /// *colours: the number of colours. The default refuses.
  virtual bool ColourRows(double distance, std::uint64_t seed, int* colours, std::string* error);
  virtual bool ScoreBlockMoves(const BlockMoveQuery& query, BlockMoves* result,
                               std::string* error) const;
  /// The stochastic gradient of L at the last FactorizeKernel and SolveSharedOutputs, from the
  /// rows where they live (MumpsCholesky: each rank its own rows' entries, so that B never comes
  /// to one process; only the n leverage entries and their errors return). The default refuses.
  virtual bool StochasticGradientOnRows(const StochasticGradientQuery& query,
                                        StochasticGradient* result, std::string* error) const;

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
