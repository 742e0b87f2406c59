// What only a factorisation whose rows of K live on MPI ranks gives (MumpsCholesky): K assembled
// where it is factorised, the per-sample state a flip round reads kept there, the probes' colouring
// made there, and passes over the rows. A caller holding a Factorization reaches it through
// Factorization::distributed(), which is nullptr for the solvers of one process.
//
// The passes themselves (the local predictive, the flip round's scores, the stochastic gradient,
// the robust start's neighbour medians) belong to the likelihood layer
// (src/likelihood/rank_passes/); they reach the rows through RunRowPass.
#ifndef LEVGP_LINALG_DISTRIBUTED_FACTORIZATION_H_
#define LEVGP_LINALG_DISTRIBUTED_FACTORIZATION_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/linalg/factorization.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {

namespace internal {
class RankRows;  // src/linalg/mpi/rank_rows.h
}  // namespace internal

/// A Factorization over the ranks of an MpiSession (mpi_session.h). Every call is made on rank 0
/// and is collective over the ranks.
class LEVGP_EXPORT DistributedFactorization : public Factorization {
 public:
  DistributedFactorization* distributed() final { return this; }
  const DistributedFactorization* distributed() const final { return this; }

  /// Assembly of K where it is factorised (on each MPI rank, from points, so that neither K's
  /// pattern nor its values ever gather in one process). AnalyseKernel analyses the pattern of
  /// the compact `kernel`'s K on the training `points` (n x d, as given to the kernel; the pairs
  /// NeighbourPattern finds in the kernel's scaled inputs); FactorizeKernel then factorises
  /// K_ij = M(g_i, g_j) k(x_i, x_j) + (w2 + added) [i == j] for a kernel of the same support, bit
  /// for bit what KernelMatrix::AssembleSparse plus a diagonal `added` (the jitter) gives.
  virtual bool AnalyseKernel(const Kernel& kernel, const Eigen::MatrixXd& points,
                             std::string* error) = 0;
  virtual bool FactorizeKernel(const Kernel& kernel, Modulation modulation,
                               const Eigen::VectorXd& leverage, double added,
                               std::string* error) = 0;
  /// AnalyseKernel on samples that live on the ranks (rank_samples.h): the points are the ranks'
  /// blocks, so no process is given or gathers them, and their outputs go with them for
  /// ShareOutputsOnRanks. FactorizeKernel and the rest then work as after AnalyseKernel.
  virtual bool AnalyseKernelOnRanks(const Kernel& kernel, const RankSamples& samples,
                                    std::string* error) = 0;

  /// Per-sample state kept where the rows of K live (after AnalyseKernel, each rank its own rows),
  /// so that a flip round moves no n-vector through one process: the outputs Y (ShareOutputs,
  /// once per analysis); alpha = K^-1 Y (SolveSharedOutputs, after each FactorizeKernel;
  /// *data_fit = sum Y o alpha); diag(K^-1) (ShareInverseDiagonal from here, or
  /// ProbeDiagonalOnRows, which keeps ProbeDiagonal's estimates there, floored at 1 / K_ii).
  /// GatherSolution brings alpha here when a caller needs it (empty before SolveSharedOutputs).
  virtual bool ShareOutputs(const Eigen::MatrixXd& outputs, std::string* error) = 0;
  /// ShareOutputs after AnalyseKernelOnRanks: the outputs the rows brought with them, minus
  /// `offset` (one value per output).
  virtual bool ShareOutputsOnRanks(const Eigen::RowVectorXd& offset, std::string* error) = 0;
  virtual bool SolveSharedOutputs(double* data_fit, std::string* error) = 0;
  virtual Eigen::MatrixXd GatherSolution() const = 0;
  virtual bool ShareInverseDiagonal(const Eigen::VectorXd& diagonal, std::string* error) = 0;
  virtual bool ProbeDiagonalOnRows(const std::vector<int>& colour, int colours,
                                   const Eigen::VectorXd& sign, int block,
                                   const std::function<bool()>& should_stop,
                                   std::string* error) = 0;
  /// The probes' colouring made where the rows live (likelihood/probed_diagonal.h): rows closer
  /// than `distance` in the kernel's scaled coordinates never share a colour, each row's sign is
  /// RowSign(seed, row) (src/linalg/probe_signs.h). ProbeDiagonal and ProbeDiagonalOnRows given
  /// no colours and no signs then use it (and its number of colours), until the next analysis.
  /// *colours: the number of colours.
  virtual bool ColourRows(double distance, std::uint64_t seed, int* colours,
                          std::string* error) = 0;

  /// Rows of K (samples) of the last successful AnalyseKernel or AnalyseKernelOnRanks; 0 before.
  virtual int num_rows() const = 0;

  /// The per-sample state a pass over the rows reads (RunRowPass's `needs`, a sum of these).
  enum RowState : unsigned {
    kRowOutputs = 1,          ///< ShareOutputs (or ShareOutputsOnRanks) since the analysis.
    kRowSolution = 2,         ///< SolveSharedOutputs since the last FactorizeKernel.
    kRowInverseDiagonal = 4,  ///< ShareInverseDiagonal or ProbeDiagonalOnRows since then.
  };
  /// For levgp's own passes over the rows (src/likelihood/rank_passes/; not an extension point,
  /// since internal::RankRows is private): after AnalyseKernel and with the state `needs` names
  /// in place, has the other ranks run the pass registered under `code`
  /// (src/linalg/mpi/row_pass.h) and runs `on_root` here, each over its rank's rows. With a
  /// `kernel`, kernel_changed tells on_root whether the ranks' k(x_i, x_j) must be recomputed for
  /// it (RankRows::ShareKernel). False with a message naming `pass` when the state is missing or
  /// on_root fails (a failed solve).
  virtual bool RunRowPass(
      int code, const char* pass, unsigned needs, const Kernel* kernel,
      const std::function<bool(internal::RankRows& rows, bool kernel_changed)>& on_root,
      std::string* error) const = 0;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_DISTRIBUTED_FACTORIZATION_H_
