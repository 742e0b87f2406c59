// The probes of diag(K^-1) (likelihood/probed_diagonal.h) on MUMPS's ranks: their colouring,
// their right-hand sides and the one entry of each solution row that probing keeps.
#include <mpi.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "linalg/mpi/group.h"
#include "linalg/mpi/rank_colouring.h"
#include "linalg/mumps/mumps_instance.h"
#include "linalg/probe_signs.h"

namespace levgp {
namespace internal {

void MumpsInstance::ProbeSetup(const std::vector<int>* colour, const Eigen::VectorXd* sign,
                               int colours, int block, bool on_rows, bool from_ranks) {
  Group& group = TheGroup();
  int sizes[5] = {0, colours, block, on_rows ? 1 : 0, from_ranks ? 1 : 0};
  std::vector<int> packed, counts, offsets;
  if (group.rank == 0 && !from_ranks) {
    sizes[0] = static_cast<int>(colour->size());
    packed.resize(colour->size());
    for (size_t i = 0; i < colour->size(); ++i)
      packed[i] = 2 * (*colour)[i] + ((*sign)[static_cast<Eigen::Index>(i)] < 0.0 ? 1 : 0);
  }
  MPI_Bcast(sizes, 5, MPI_INT, 0, group.comm);
  probe_block_ = sizes[2];
  probe_on_rows_ = sizes[3] != 0;
  if (probe_on_rows_)
    rank_rows_.mutable_inverse_diagonal()->assign(rank_rows_.own(),
                                                  std::numeric_limits<double>::quiet_NaN());
  if (sizes[4] != 0) {
    probe_n_ = rank_rows_.n();
    probe_colours_ = rank_colours_;
    probe_code_ = rank_code_;
    return;
  }
  probe_n_ = sizes[0];
  probe_colours_ = sizes[1];
  RowBlocks(probe_n_, 1, &counts, &offsets);
  probe_code_.resize(counts[group.rank]);
  MPI_Scatterv(packed.data(), counts.data(), offsets.data(), MPI_INT, probe_code_.data(),
               counts[group.rank], MPI_INT, 0, group.comm);
}

std::vector<int> MumpsInstance::GatherRowColours() {
  Group& group = TheGroup();
  std::vector<int> counts, offsets, all;
  RowBlocks(rank_rows_.n(), 1, &counts, &offsets);
  if (group.rank == 0) all.resize(rank_rows_.n());
  MPI_Gatherv(rank_code_.data(), static_cast<int>(rank_code_.size()), MPI_INT, all.data(),
              counts.data(), offsets.data(), MPI_INT, 0, group.comm);
  for (int& code : all) code >>= 1;
  return all;
}

int MumpsInstance::ColourRows(double distance, std::uint64_t seed) {
  Group& group = TheGroup();
  unsigned long long seed_bits = seed;
  MPI_Bcast(&distance, 1, MPI_DOUBLE, 0, group.comm);
  MPI_Bcast(&seed_bits, 1, MPI_UNSIGNED_LONG_LONG, 0, group.comm);
  internal::RankPoints own;
  own.ids.assign(rank_rows_.ids().begin(), rank_rows_.ids().begin() + rank_rows_.own());
  own.coordinates.assign(
      rank_rows_.points().begin(),
      rank_rows_.points().begin() + static_cast<size_t>(rank_rows_.own()) * rank_rows_.dims());
  const std::vector<int> colour = internal::ColourAcrossRanks(
      group.comm, rank_rows_.kernel(), rank_rows_.dims(), own, distance, &rank_colours_);
  std::vector<int> destination(rank_rows_.own()), items(2 * static_cast<size_t>(rank_rows_.own()));
  for (int a = 0; a < rank_rows_.own(); ++a) {
    destination[a] = RowOwner(rank_rows_.n(), rank_rows_.ids()[a]);
    items[2 * a] = rank_rows_.ids()[a];
    items[2 * a + 1] =
        2 * colour[a] + (internal::RowSign(seed_bits, rank_rows_.ids()[a]) < 0.0 ? 1 : 0);
  }
  const std::vector<int> received = SendToRanks(destination, items, 2);
  const int begin = RowBegin(rank_rows_.n(), group.rank);
  rank_code_.assign(RowBegin(rank_rows_.n(), group.rank + 1) - begin, 0);
  for (size_t t = 0; t < received.size(); t += 2) rank_code_[received[t] - begin] = received[t + 1];
  return rank_colours_;
}

bool MumpsInstance::ProbeBlock(int first, Eigen::VectorXd* diagonal) {
  Group& group = TheGroup();
  const int n = probe_n_;
  const int width = std::min(probe_block_, probe_colours_ - first);
  const int begin = RowBegin(n, group.rank);
  const int local = static_cast<int>(probe_code_.size());
  std::vector<MUMPS_INT> rhs_rows(std::max(local, 1));
  std::vector<double> rhs(static_cast<size_t>(std::max(local, 1)) * width, 0.0);
  for (int k = 0; k < local; ++k) {
    rhs_rows[k] = begin + k + 1;
    const int c = (probe_code_[k] >> 1) - first;
    if (c >= 0 && c < width)
      rhs[static_cast<size_t>(c) * local + k] = (probe_code_[k] & 1) != 0 ? -1.0 : 1.0;
  }
  std::vector<MUMPS_INT> rows;
  std::vector<double> solution;
  const bool solved = SolveDistributed(&rhs_rows, &rhs, local, width, &rows, &solution);
  rhs = std::vector<double>();
  if (!solved) return false;
  const int solution_rows = id_.info[22];

  // Ask each owner for the codes of the solution rows it holds, in owner order.
  std::vector<int> ask_counts(group.size, 0);
  std::vector<int> owner(solution_rows);
  for (int k = 0; k < solution_rows; ++k) ++ask_counts[owner[k] = RowOwner(n, rows[k] - 1)];
  const std::vector<int> ask_offsets = Displacements(ask_counts);
  std::vector<int> asked(solution_rows), slot(solution_rows);
  std::vector<int> fill = ask_offsets;
  for (int k = 0; k < solution_rows; ++k) {
    slot[k] = fill[owner[k]]++;
    asked[slot[k]] = static_cast<int>(rows[k]) - 1;
  }
  std::vector<int> told_counts(group.size);
  MPI_Alltoall(ask_counts.data(), 1, MPI_INT, told_counts.data(), 1, MPI_INT, group.comm);
  const std::vector<int> told_offsets = Displacements(told_counts);
  std::vector<int> wanted(told_offsets[group.size - 1] + told_counts[group.size - 1]);
  MPI_Alltoallv(asked.data(), ask_counts.data(), ask_offsets.data(), MPI_INT, wanted.data(),
                told_counts.data(), told_offsets.data(), MPI_INT, group.comm);
  for (int& row : wanted) row = probe_code_[row - begin];
  std::vector<int> codes(solution_rows);
  MPI_Alltoallv(wanted.data(), told_counts.data(), told_offsets.data(), MPI_INT, codes.data(),
                ask_counts.data(), ask_offsets.data(), MPI_INT, group.comm);

  std::vector<int> kept_rows;
  std::vector<double> kept_values;
  for (int k = 0; k < solution_rows; ++k) {
    const int code = codes[slot[k]];
    const int c = (code >> 1) - first;
    if (c < 0 || c >= width) continue;
    kept_rows.push_back(static_cast<int>(rows[k]) - 1);
    const double value = solution[static_cast<size_t>(c) * solution_rows + k];
    kept_values.push_back((code & 1) != 0 ? -value : value);
  }
  if (probe_on_rows_) {
    std::vector<double>& inverse_diagonal = *rank_rows_.mutable_inverse_diagonal();
    rank_rows_.RouteToOwners(kept_rows, kept_values, 1, &inverse_diagonal);
    if (first + width < probe_colours_) return true;
    // The last block: every row has its estimate, floored at 1 / K_ii ((K^-1)_ii >= 1 / K_ii,
    // the Schur complement of K_ii being at most K_ii), as MarginalLikelihood floors its own.
    int missing = 0, all_missing = 0;
    for (int a = 0; a < rank_rows_.own(); ++a) {
      if (std::isnan(inverse_diagonal[a])) ++missing;
      inverse_diagonal[a] = std::max(inverse_diagonal[a], 1.0 / rank_rows_.diagonal()[a]);
    }
    MPI_Allreduce(&missing, &all_missing, 1, MPI_INT, MPI_SUM, group.comm);
    return all_missing == 0;
  }
  const RootGather gather(group.comm, static_cast<int>(kept_rows.size()));
  const std::vector<int> all_rows = gather.Gather(kept_rows.data(), 1);
  const std::vector<double> all_values = gather.Gather(kept_values.data(), 1);
  for (size_t k = 0; k < all_rows.size(); ++k) (*diagonal)[all_rows[k]] = all_values[k];
  return true;
}

}  // namespace internal
}  // namespace levgp
