// Sparse Cholesky by MUMPS, the distributed multifrontal solver, behind the Factorization contract
// of CholmodCholesky and the DistributedFactorization services. This header shows no MPI or MUMPS
// type: MUMPS's headers stay in src/linalg/mumps/ (and the files that hold its instance), MPI's in
// src/linalg/mpi/, all built only with LEVGP_WITH_MPI (HasMumps()).
//
// Every call is made on rank 0 and is collective over the MpiSession's ranks (mpi_session.h): rank
// 0 broadcasts the step, ranks > 0 follow it in MpiSession::ServeWorkers. MUMPS runs in symmetric
// positive definite mode (SYM = 1) with distributed assembled input (ICNTL(18) = 3): each rank
// gives MUMPS the lower-triangle entries of its block of rows. Either rank 0 holds K and sends
// each rank its entries, the rows cut into R contiguous blocks (AnalysePattern, Factorize), or the
// ranks find their rows' neighbours and assemble their own entries from their points and a halo,
// the samples cut into spatially coherent blocks (AnalyseKernel, FactorizeKernel: what
// MarginalLikelihood uses; docs/scale_out.md); the same rows then answer the passes over the rows
// (RunRowPass: the local predictive, the flip round's scores, the stochastic gradient).
#ifndef LEVGP_LINALG_MUMPS_CHOLESKY_H_
#define LEVGP_LINALG_MUMPS_CHOLESKY_H_

#include <memory>
#include <vector>

#include "levgp/export.h"
#include "levgp/linalg/distributed_factorization.h"

namespace levgp {

/// Factorization by MUMPS: analysis once per pattern (JOB = 1), numeric factorisation per value
/// (JOB = 2) with the determinant (ICNTL(33)), dense multi-right-hand-side solves (JOB = 3), and
/// the sparse inverse subset as MUMPS's selected entries of the inverse (ICNTL(30)).
class LEVGP_EXPORT MumpsCholesky : public DistributedFactorization {
 public:
  /// Fill-reducing ordering of the analysis (ICNTL(7)); stats().ordering says which one MUMPS used.
  enum class Ordering {
    /// METIS nested dissection (ICNTL(7) = 5), as CholmodCholesky's default, on rank 0. The
    /// PT-Scotch build of MUMPS (which levgp's CMake prefers) has no METIS and uses Scotch's
    /// nested dissection instead (stats().ordering: "scotch"); at 10^6 samples it took 85.5 s
    /// against METIS's 104 s, for 517 against 503 Gflop per factorisation (docs/scale_out.md).
    kMetis,
    kAuto,  ///< MUMPS's own choice (ICNTL(7) = 7).
    kAmd,   ///< Approximate minimum degree (ICNTL(7) = 0).
    /// Parallel analysis (ICNTL(28) = 2): PT-Scotch's nested dissection on every rank's part of
    /// the graph (ICNTL(29) = 1), so that no rank gathers all of K's pattern. Needs the PT-Scotch
    /// build of MUMPS (Debian: libmumps-ptscotch-dev, found by levgp's CMake); without it MUMPS
    /// falls back to METIS on rank 0, and stats().ordering says so.
    kPtScotch,
  };

  MumpsCholesky();  ///< Uses Ordering::kMetis.
  explicit MumpsCholesky(Ordering ordering);
  ~MumpsCholesky() override;
  MumpsCholesky(const MumpsCholesky&) = delete;
  MumpsCholesky& operator=(const MumpsCholesky&) = delete;

  bool AnalysePattern(const SparseMatrix& lower, std::string* error) override;
  /// On a matrix that is not positive definite returns false with MUMPS's INFOG(1) and INFOG(2)
  /// named in *error (so FactorizeWithJitter retries as with CHOLMOD).
  bool Factorize(const SparseMatrix& lower, std::string* error) override;
  /// rhs and the solution live on rank 0 only (ICNTL(20) = 0, ICNTL(21) = 0).
  Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const override;
  /// log(RINFOG(12)) + INFOG(34) log 2 of the last factorisation (ICNTL(33) = 1).
  double LogDeterminant() const override;
  /// MUMPS's entries of the inverse (ICNTL(30) = 1) on the pattern of the analysed lower triangle.
  SparseMatrix SparseInverseSubset() const override;
  /// The diagonal alone by ICNTL(30): far cheaper than SparseInverseSubset().diagonal().
  Eigen::VectorXd InverseDiagonal() const override;
  /// Probes and solutions stay distributed: each rank builds its own rows of each probe block
  /// (ICNTL(20) = 10), MUMPS leaves the solution on the ranks that eliminated each row
  /// (ICNTL(21) = 1), and rank 0 receives one entry per row.
  Eigen::VectorXd ProbeDiagonal(const std::vector<int>& colour, int colours,
                                const Eigen::VectorXd& sign, int block,
                                const std::function<bool()>& should_stop) const override;
  /// K assembled on the ranks: rank 0 sends each rank a block of consecutive samples; the ranks
  /// cut space into spatially coherent blocks between them (recursive coordinate bisection) and
  /// find each block's halo (the points of other blocks within the support) from the blocks'
  /// bounding boxes; each rank finds its rows' neighbours itself and computes its entries. No
  /// process holds K's pattern or values: rank 0 keeps which points each rank holds, and per
  /// factorisation sends the kernel (when it changed) and the leverages. SparseInverseSubset
  /// gathers the pattern onto rank 0 for its own call.
  bool AnalyseKernel(const Kernel& kernel, const Eigen::MatrixXd& points,
                     std::string* error) override;
  bool FactorizeKernel(const Kernel& kernel, Modulation modulation, const Eigen::VectorXd& leverage,
                       double added, std::string* error) override;
  /// The ranks start from their blocks of the data set (rank_samples.h) instead of rank 0's
  /// consecutive blocks, and each row's outputs travel with it through the cut.
  bool AnalyseKernelOnRanks(const Kernel& kernel, const RankSamples& samples,
                            std::string* error) override;
  /// The flip round's per-sample state on the ranks (after AnalyseKernel;
  /// DistributedFactorization): each rank keeps its rows' outputs, alpha (with its halo's, from
  /// their owners) and diag(K^-1). SolveSharedOutputs gives MUMPS each rank's rows of Y as
  /// right-hand sides (ICNTL(20) = 10) and sends the distributed solution (ICNTL(21) = 1) to the
  /// rows' owners, through a directory of which rank holds which sample.
  bool ShareOutputs(const Eigen::MatrixXd& outputs, std::string* error) override;
  bool ShareOutputsOnRanks(const Eigen::RowVectorXd& offset, std::string* error) override;
  bool SolveSharedOutputs(double* data_fit, std::string* error) override;
  Eigen::MatrixXd GatherSolution() const override;
  bool ShareInverseDiagonal(const Eigen::VectorXd& diagonal, std::string* error) override;
  bool ProbeDiagonalOnRows(const std::vector<int>& colour, int colours, const Eigen::VectorXd& sign,
                           int block, const std::function<bool()>& should_stop,
                           std::string* error) override;
  /// The ranks colour their own rows between them (boundary rows by Jones-Plassmann rounds, the
  /// rest greedily in Morton order; on one rank ColourByDistance's colouring) under the kernel of
  /// the last FactorizeKernel.
  bool ColourRows(double distance, std::uint64_t seed, int* colours, std::string* error) override;
  int num_rows() const override;
  /// Each rank runs the pass over its own rows (linalg/mpi/rank_rows.h); rank 0 sends what the
  /// pass sends and receives what it gathers, never K.
  bool RunRowPass(int code, const char* pass, unsigned needs, const Kernel* kernel,
                  const std::function<bool(internal::RankRows& rows, bool kernel_changed)>& on_root,
                  std::string* error) const override;
  /// After ColourRows, on rank 0: every sample's colour (n ints, gathered; for tests and
  /// benchmarks).
  std::vector<int> row_colours() const;
  /// Points the ranks hold beyond their own rows (the halos, summed) after AnalyseKernel.
  long long halo_points() const;
  /// After AnalyseKernel, on rank 0: the rank that holds each sample as one of its rows (for
  /// tests and benchmarks of the partition; n ints).
  std::vector<int> row_ranks() const;
  const FactorizationStats& stats() const override;
  /// Ranks MUMPS runs on (the MpiSession's size).
  int ranks() const;

 private:
  struct Impl;
  // AnalyseKernel and AnalyseKernelOnRanks: from rank 0's points, or (samples != 0) the ranks'.
  bool AnalyseKernelFrom(const Kernel& kernel, int n, int dims, const Eigen::MatrixXd* points,
                         int samples, std::string* error);
  // MUMPS's entries of the inverse at the pattern of `wanted` (lower triangle).
  SparseMatrix InverseEntries(const SparseMatrix& wanted) const;

  std::unique_ptr<Impl> impl_;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_MUMPS_CHOLESKY_H_
