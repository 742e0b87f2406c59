// One MUMPS instance, the same on every rank of the MPI group: MumpsCholesky drives it on rank 0,
// and MpiServeWorkers (mpi/serve_workers.cc) runs the same member on the other ranks for each step
// rank 0 announces (mpi/protocol.h). Rank 0 passes the matrices and queries; ranks > 0 pass
// nothing and receive their part in the member itself. MUMPS runs in symmetric positive definite
// mode (SYM = 1) with distributed assembled input (ICNTL(18) = 3): each rank gives MUMPS the
// lower-triangle entries of its rows, either sent by rank 0 (Analyse, Factorize) or assembled from
// its RankRows (AnalyseKernel, FactorizeKernel). MUMPS's INFOG and RINFOG are global (the same on
// every rank), so only rank 0 reads them.
#ifndef LEVGP_SRC_LINALG_MUMPS_MUMPS_INSTANCE_H_
#define LEVGP_SRC_LINALG_MUMPS_MUMPS_INSTANCE_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/sparse_matrix.h"
#include "linalg/mpi/rank_rows.h"
#include "linalg/mumps/dmumps.h"

namespace levgp {
namespace internal {

class MumpsInstance {
 public:
  /// icntl7: ICNTL(7), or kParallelCode for PT-Scotch's parallel analysis.
  explicit MumpsInstance(int icntl7);
  ~MumpsInstance();
  MumpsInstance(const MumpsInstance&) = delete;
  MumpsInstance& operator=(const MumpsInstance&) = delete;

  bool initialized() const { return initialized_; }
  const DMUMPS_STRUC_C& id() const { return id_; }
  /// The rows of K on this rank after AnalyseKernel (what the passes over the rows read).
  RankRows& rank_rows() { return rank_rows_; }
  const RankRows& rank_rows() const { return rank_rows_; }

  // K given on rank 0: rows are cut into `size` contiguous blocks; rank r gets the lower-triangle
  // entries of its rows.
  void Analyse(const SparseMatrix* lower);
  void Factorize(const SparseMatrix* lower, int icntl14);
  // rhs (rank 0: n x nrhs, overwritten by the solution).
  void Solve(Eigen::MatrixXd* rhs);
  // Entries of the inverse (ICNTL(30) = 1) at the 1-based column pointers / rows given on rank 0;
  // MUMPS writes them into values and may reorder the arrays, which the caller reads back.
  void Inverse(std::vector<MUMPS_INT>* pointers, std::vector<MUMPS_INT>* rows,
               std::vector<double>* values);

  // K assembled on the ranks (RankRows::Distribute, then MUMPS's analysis of each rank's lower
  // entries (i, j), j <= i).
  void AnalyseKernel(const Kernel* kernel, const Eigen::MatrixXd* points, int samples);
  // One factorisation of K assembled on the ranks (RankRows::AssembleLower).
  void FactorizeKernel(const Kernel* kernel, Modulation modulation, const Eigen::VectorXd* leverage,
                       double added, bool kernel_changed, int icntl14);
  // The pattern of K's lower triangle, gathered from the ranks' entries onto rank 0 (for MUMPS's
  // entries of the inverse, which are asked for there).
  SparseMatrix GatherLowerPattern();
  // DistributedFactorization::SolveSharedOutputs: alpha = K^-1 Y on the ranks (SolveOnRows). Rank
  // 0 receives sum Y o alpha. False (on every rank) when MUMPS failed.
  bool SolveShared(double* data_fit);

  // Probing (Factorization::ProbeDiagonal), set up once per call: every rank learns n, the number
  // of colours and the block width, and receives the colours and signs of its own rows, packed as
  // 2 colour + (sign < 0); or, with `from_ranks`, takes those ColourRows left.
  void ProbeSetup(const std::vector<int>* colour, const Eigen::VectorXd* sign, int colours,
                  int block, bool on_rows, bool from_ranks);
  // One probe block, colours [first, first + width): each rank builds the probes of its own rows
  // (distributed right-hand sides, ICNTL(20) = 10) and MUMPS leaves the solution distributed
  // (ICNTL(21) = 1) over the rows each rank eliminated (ISOL_loc, known only after the solve).
  // Each rank asks the owners of its solution rows for their colour and sign, keeps the one entry
  // per row that probing needs, and rank 0 gathers them into (*diagonal). No rank ever holds more
  // than its own rows of a block. False (on every rank) when MUMPS failed: INFOG is global.
  bool ProbeBlock(int first, Eigen::VectorXd* diagonal);
  // DistributedFactorization::ColourRows: the ranks colour their own rows between them
  // (rank_colouring.h) under the kernel of the last factorisation, draw each row's sign
  // (probe_signs.h) and leave the codes, 2 colour + (sign < 0), with the rows' directory ranks,
  // where ProbeBlock reads them. Rank 0 learns the number of colours.
  int ColourRows(double distance, std::uint64_t seed);
  // MumpsCholesky::row_colours: the codes ColourRows left, gathered in sample order on rank 0.
  std::vector<int> GatherRowColours();
  int rank_colours() const { return rank_colours_; }  // of the last ColourRows

 private:
  // K X = R on the rows where they live (RankRows::RowSolver): the right-hand sides by row
  // (ICNTL(20) = 10), the solution left distributed (ICNTL(21) = 1), then sent to the rows'
  // owners and halos.
  bool SolveOnRows(const std::vector<double>& own_rhs, int width, std::vector<double>* solution);
  // One solve with distributed right-hand sides (ICNTL(20) = 10): this rank's `local` rows
  // (rhs_rows, 1-based) of `nrhs` columns in rhs, column-major with leading dimension
  // max(local, 1). MUMPS leaves the solution distributed (ICNTL(21) = 1) over the INFO(23) rows
  // this rank eliminated: *rows (1-based) and *solution (column-major, leading dimension
  // max(INFO(23), 1)). False (on every rank: INFOG is global) when MUMPS failed.
  bool SolveDistributed(std::vector<MUMPS_INT>* rhs_rows, std::vector<double>* rhs, int local,
                        int nrhs, std::vector<MUMPS_INT>* rows, std::vector<double>* solution);
  // MUMPS's analysis (JOB = 1) of this rank's entries rows_, cols_.
  void AnalyseEntries();

  DMUMPS_STRUC_C id_{};
  bool initialized_ = false;
  std::vector<MUMPS_INT> rows_, cols_;  // this rank's entries, 1-based
  std::vector<double> values_;
  std::vector<int> order_;             // rank 0: storage index of K for each slot sent
  std::vector<int> counts_, offsets_;  // rank 0: slots per rank
  RankRows rank_rows_;
  int probe_n_ = 0, probe_colours_ = 0, probe_block_ = 1;
  std::vector<int> probe_code_;  // this rank's rows: 2 colour + (sign < 0)
  std::vector<int> rank_code_;   // the same, from ColourRows
  int rank_colours_ = 0;
  bool probe_on_rows_ = false;  // the estimates go to their rows' owners, not to rank 0
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MUMPS_MUMPS_INSTANCE_H_
