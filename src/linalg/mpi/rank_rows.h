// The rows of K where they live: on every rank of the MPI group, a spatially coherent block of the
// samples (its own rows) and the halo of points within the support of one of them, with the rows'
// neighbour lists and k(x_i, x_j), and the per-sample state a flip round reads (outputs, alpha,
// diag(K^-1)). The factorisation that owns them (mumps/mumps_instance.h) gives MUMPS their lower
// triangle and solves with them; passes over them (row_pass.h) read them. Every member that sends
// or receives is collective over the group: all ranks call it, in the same order. Only built with
// MUMPS.
#ifndef LEVGP_SRC_LINALG_MPI_RANK_ROWS_H_
#define LEVGP_SRC_LINALG_MPI_RANK_ROWS_H_

#include <mpi.h>

#include <Eigen/Core>
#include <functional>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "linalg/mpi/group.h"
#include "linalg/mpi/spatial_cut.h"

namespace levgp {
namespace internal {

class RankRows {
 public:
  /// K X = R with R's rows as right-hand sides where they live (own_rhs: this rank's own rows,
  /// row-major, `width` each); *solution receives X's rows of this rank's points (own rows first,
  /// then the halo, row-major). False (on every rank) when the solve failed.
  using RowSolver = std::function<bool(const std::vector<double>& own_rhs, int width,
                                       std::vector<double>* solution)>;
  void set_solver(RowSolver solver) { solver_ = std::move(solver); }
  bool SolveOnRows(const std::vector<double>& own_rhs, int width,
                   std::vector<double>* solution) const {
    return solver_(own_rhs, width, solution);
  }

  /// Assembly on the ranks (DistributedFactorization::AnalyseKernel). Rank 0 sends each rank a
  /// block of consecutive rows (the directory's, RowBegin) with the kernel; the ranks then cut
  /// space into one spatially coherent block each and find their halos, the points of other
  /// blocks within the support of one of theirs (spatial_cut.h), so that no rank orders or
  /// searches all the points. Each rank holds its own rows first, then the halo, both in
  /// increasing sample order, finds its rows' neighbours among them by the criterion of
  /// NeighbourPattern (so the pattern is K's, entry for entry) and keeps them in increasing sample
  /// order, so that its local predictives add in the order of the one-process loop. Rank 0 keeps
  /// only which points each rank holds, to send per-point values (leverages, weights) and place
  /// what returns.
  ///
  /// With `samples` (a RankSamples handle) the points are the ranks' own blocks of the data set
  /// (rank_samples.h) instead of rank 0's, and the outputs travel with them through the cut, to be
  /// shared by ShareBlockOutputs: no process ever holds all of X or Y.
  void Distribute(const Kernel* kernel, const Eigen::MatrixXd* points, int samples);
  /// The values of this rank's lower-triangle entries (ForEachLowerEntry's order) for one
  /// factorisation: the kernel (see ShareKernel), the modulation and the jitter, and each rank's
  /// leverages (n plus the halo values instead of K's non-zeros). The order of operations is
  /// KernelMatrix::AssembleSparse's, then the jitter.
  void AssembleLower(const Kernel* kernel, Modulation modulation, const Eigen::VectorXd* leverage,
                     double added, bool kernel_changed, std::vector<double>* values);

  /// Rank 0 broadcasts the kernel; when it changed every rank recomputes k(x_i, x_j) of its rows'
  /// entries. Returns the noise w2 (sent every time: the flip search's noise stages change it
  /// alone).
  double ShareKernel(const Kernel* kernel, bool changed);
  /// Rank 0 sends each rank the values[] of its points (own rows, then halo), `width` per point.
  std::vector<double> ScatterPointValues(const std::function<void(int id, double* out)>& values,
                                         int width) const;
  /// The halo rows of `values` ((own + halo) x width, row-major) from their owners.
  void ShareHalo(std::vector<double>* values, int width) const;
  /// `width` values per sample of `samples`, from wherever they are, into this rank's rows of
  /// own_values (own x width): through the directory (one hop) to the owner (another).
  void RouteToOwners(const std::vector<int>& samples, const std::vector<double>& values, int width,
                     std::vector<double>* own_values) const;
  /// Every rank's own rows of `own` (`width` values each, row-major) gathered on rank 0, which
  /// calls visit(sample id, its row's width values) for each sample.
  template <typename Visit>
  void GatherOwnRows(const double* own, int width, const Visit& visit) const;

  /// DistributedFactorization::ShareOutputs: rank 0 sends each rank its rows of Y.
  void ShareOutputs(const Eigen::MatrixXd* outputs);
  /// DistributedFactorization::ShareOutputsOnRanks: Y of the own rows is what came with them
  /// through the cut, minus rank 0's offset (one value per output).
  void ShareBlockOutputs(const Eigen::RowVectorXd* offset);
  /// DistributedFactorization::GatherSolution: every rank's rows of alpha, placed on rank 0.
  Eigen::MatrixXd GatherSolution() const;
  /// DistributedFactorization::ShareInverseDiagonal: rank 0 sends each rank its rows of
  /// diag(K^-1).
  void ShareInverseDiagonal(const Eigen::VectorXd* diagonal);

  /// visit(a, e) for every entry e of own row a that MUMPS holds (column <= row), in MUMPS's
  /// order.
  template <typename Visit>
  void ForEachLowerEntry(const Visit& visit) const {
    for (int a = 0; a < own_; ++a)
      for (int e = pointers_[a]; e < pointers_[a + 1]; ++e)
        if (ids_[columns_[e]] <= ids_[a]) visit(a, e);
  }

  int n() const { return n_; }      ///< Samples over all ranks.
  int own() const { return own_; }  ///< This rank's own rows.
  int dims() const { return dims_; }
  /// Sample ids of this rank's points: own rows first, then the halo.
  const std::vector<int>& ids() const { return ids_; }
  /// Own row a's neighbours (local indices, both triangles, in sample order) are
  /// columns()[pointers()[a] .. pointers()[a + 1]), with k(x_i, x_j) in base() at the same slots.
  const std::vector<int>& pointers() const { return pointers_; }
  const std::vector<int>& columns() const { return columns_; }
  const std::vector<double>& base() const { return base_; }
  /// Coordinates of this rank's points, row-major.
  const std::vector<double>& points() const { return local_points_; }
  const double* Point(int local) const {
    return local_points_.data() + static_cast<size_t>(local) * dims_;
  }
  /// The kernel, modulation and leverages (of every local point) of the last AssembleLower.
  const Kernel& kernel() const { return kernel_; }
  Modulation modulation() const { return modulation_; }
  const Eigen::VectorXd& leverage() const { return local_leverage_; }
  int block_width() const { return block_width_; }  ///< Outputs read on the ranks, per row.
  /// Per-sample state: Y of the own rows and alpha of every local point (outputs_width() per row,
  /// row-major), diag(K^-1) and K_ii (without jitter, at the last AssembleLower) of the own rows.
  int outputs_width() const { return m_; }
  const std::vector<double>& outputs() const { return outputs_; }
  const std::vector<double>& alpha() const { return alpha_; }
  std::vector<double>* mutable_alpha() { return &alpha_; }
  const std::vector<double>& inverse_diagonal() const { return inverse_diagonal_; }
  std::vector<double>* mutable_inverse_diagonal() { return &inverse_diagonal_; }
  const std::vector<double>& diagonal() const { return diagonal_; }

  long long halo_points() const { return halo_points_; }  ///< Rank 0.
  /// Rank 0: the rank that holds each sample as one of its rows (empty before Distribute).
  std::vector<int> row_ranks() const;

 private:
  // Rank 0 sends rank r the rows [RowBegin(n, r), RowBegin(n, r + 1)) of the points.
  RankPoints ScatterRowBlocks(const Eigen::MatrixXd* points) const;
  // Rank 0 learns which points each rank holds (point_ids_ and its runs) from the ranks.
  void GatherPointIds();
  // The directory of the samples in [RowBegin(n, rank), RowBegin(n, rank + 1)): which rank holds
  // each as one of its rows, and at which local index. Values MUMPS leaves on any rank (its
  // distributed solutions) find their row through it.
  void BuildDirectory();
  // The halo exchange: every halo point asks the directory for its owner, which learns which of
  // its rows each rank needs (send_rows_, grouped by rank, in the order of the asking rank's
  // slots) and tells each rank where they land (receive_slots_, grouped by source rank).
  void PlanHaloExchange();
  // This rank's rows' neighbour lists (pointers_, columns_): the local points strictly inside the
  // support in the kernel's scaled coordinates, the test of NeighbourPattern, in sample order.
  void FindNeighbours();
  // The broadcast of ShareKernel: kernel_ becomes rank 0's kernel. Returns whether it changed.
  bool ReceiveKernel(const Kernel* kernel, bool changed);
  // k(x_i, x_j) of every entry of this rank's rows under kernel_.
  void ComputeBase();

  RowSolver solver_;
  // This rank's points (own_ rows first, then the halo) with their sample ids, coordinates
  // (row-major) and leverages; its rows' neighbour lists (CSR over local indices, both triangles)
  // and k(x_i, x_j) of each entry under the last kernel.
  int n_ = 0;
  int own_ = 0;
  std::vector<int> ids_, pointers_, columns_;
  std::vector<double> local_points_, base_;
  // Y of the own rows of samples read on the ranks (Distribute with a RankSamples handle),
  // block_width_ per row; empty otherwise.
  std::vector<double> block_outputs_;
  int block_width_ = 0;
  Modulation modulation_ = Modulation::kSmooth;  // of the last AssembleLower
  Eigen::VectorXd local_leverage_;
  Kernel kernel_ = Kernel::Wendland(1.0, 1.0, 0.0);  // replaced by the first ShareKernel
  int dims_ = 0;
  // rank 0: each rank's points (own rows first) and how many of them are its rows
  std::vector<int> point_ids_, point_counts_, point_offsets_, own_counts_;
  long long halo_points_ = 0;  // rank 0
  // The directory (BuildDirectory) and the halo exchange (PlanHaloExchange).
  std::vector<int> directory_rank_, directory_row_;
  std::vector<int> send_rows_, send_counts_, send_offsets_;
  std::vector<int> receive_slots_, receive_counts_, receive_offsets_;
  // The per-sample state (see outputs_width()).
  int m_ = 0;
  std::vector<double> outputs_, alpha_, inverse_diagonal_, diagonal_;
};

template <typename Visit>
void RankRows::GatherOwnRows(const double* own, int width, const Visit& visit) const {
  Group& group = TheGroup();
  std::vector<int> counts(group.size), offsets(group.size);
  std::vector<double> all;
  if (group.rank == 0) {
    for (int r = 0; r < group.size; ++r) counts[r] = own_counts_[r] * width;
    offsets = Displacements(counts);
    all.resize(static_cast<size_t>(offsets[group.size - 1]) + counts[group.size - 1]);
  }
  MPI_Gatherv(own, own_ * width, MPI_DOUBLE, all.data(), counts.data(), offsets.data(), MPI_DOUBLE,
              0, group.comm);
  if (group.rank != 0) return;
  size_t slot = 0;
  for (int r = 0; r < group.size; ++r) {
    for (int a = 0; a < own_counts_[r]; ++a, slot += width)
      visit(point_ids_[point_offsets_[r] + a], &all[slot]);
  }
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_RANK_ROWS_H_
