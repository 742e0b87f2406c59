// The MUMPS path's traffic between ranks as single collective calls: items sent to any ranks
// (ExchangeItems) and items gathered on rank 0 (RootGather). Includes mpi.h (linalg/mpi/).
#ifndef LEVGP_SRC_LINALG_MPI_EXCHANGE_H_
#define LEVGP_SRC_LINALG_MPI_EXCHANGE_H_

#include <mpi.h>

#include <algorithm>
#include <vector>

namespace levgp {
namespace internal {

/// The first slot of each rank's run in a buffer holding counts[r] items per rank, in rank order.
inline std::vector<int> Displacements(const std::vector<int>& counts) {
  std::vector<int> offsets(counts.size(), 0);
  for (size_t r = 1; r < counts.size(); ++r) offsets[r] = offsets[r - 1] + counts[r - 1];
  return offsets;
}

inline MPI_Datatype TypeOf(const char*) { return MPI_CHAR; }
inline MPI_Datatype TypeOf(const int*) { return MPI_INT; }
inline MPI_Datatype TypeOf(const double*) { return MPI_DOUBLE; }
inline MPI_Datatype TypeOf(const long*) { return MPI_LONG; }
inline MPI_Datatype TypeOf(const long long*) { return MPI_LONG_LONG; }

/// Collective over `comm`: sends item t (items[t * width], ... width values) to rank
/// destination[t]. Returns what this rank receives, grouped by source rank in increasing order,
/// each source's items in the order it sent them, and (when asked) how many items came from each
/// rank.
template <typename T>
std::vector<T> ExchangeItems(MPI_Comm comm, const std::vector<int>& destination,
                             const std::vector<T>& items, int width,
                             std::vector<int>* from = nullptr) {
  int size = 1;
  MPI_Comm_size(comm, &size);
  std::vector<int> counts(size, 0);
  for (int r : destination) ++counts[r];
  const std::vector<int> first = Displacements(counts);
  std::vector<T> packed(items.size());
  std::vector<int> fill = first;
  for (size_t t = 0; t < destination.size(); ++t) {
    const size_t slot = static_cast<size_t>(fill[destination[t]]++);
    std::copy(items.begin() + t * width, items.begin() + (t + 1) * width,
              packed.begin() + slot * width);
  }
  std::vector<int> received(size);
  MPI_Alltoall(counts.data(), 1, MPI_INT, received.data(), 1, MPI_INT, comm);
  std::vector<int> send_counts(size), send_offsets(size), receive_counts(size);
  for (int r = 0; r < size; ++r) {
    send_counts[r] = counts[r] * width;
    send_offsets[r] = first[r] * width;
    receive_counts[r] = received[r] * width;
  }
  const std::vector<int> receive_offsets = Displacements(receive_counts);
  std::vector<T> out(static_cast<size_t>(receive_offsets[size - 1]) + receive_counts[size - 1]);
  MPI_Alltoallv(packed.data(), send_counts.data(), send_offsets.data(), TypeOf(packed.data()),
                out.data(), receive_counts.data(), receive_offsets.data(), TypeOf(out.data()),
                comm);
  if (from) *from = received;
  return out;
}

/// Every rank's items gathered on rank 0 in rank order: each rank says how many items it has
/// (collective, once), then Gather collects any number of arrays of `width` values per item.
class RootGather {
 public:
  RootGather(MPI_Comm comm, int items) : comm_(comm), items_(items) {
    int size = 1;
    MPI_Comm_size(comm, &size);
    MPI_Comm_rank(comm, &rank_);
    counts_.resize(size);
    MPI_Gather(&items_, 1, MPI_INT, counts_.data(), 1, MPI_INT, 0, comm);
    offsets_ = Displacements(counts_);
  }
  /// Items over all ranks (on rank 0; 0 elsewhere).
  int total() const { return rank_ == 0 ? offsets_.back() + counts_.back() : 0; }
  /// Collective: this rank's items (`width` values each) on rank 0, empty elsewhere.
  template <typename T>
  std::vector<T> Gather(const T* mine, int width) const {
    std::vector<int> counts = counts_, offsets = offsets_;
    for (size_t r = 0; r < counts.size(); ++r) {
      counts[r] *= width;
      offsets[r] *= width;
    }
    std::vector<T> all(static_cast<size_t>(total()) * width);
    MPI_Gatherv(mine, items_ * width, TypeOf(mine), all.data(), counts.data(), offsets.data(),
                TypeOf(mine), 0, comm_);
    return all;
  }

 private:
  MPI_Comm comm_;
  int items_;
  int rank_ = 0;
  std::vector<int> counts_, offsets_;
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_EXCHANGE_H_
