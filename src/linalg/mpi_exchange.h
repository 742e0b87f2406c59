// Point-to-point traffic of the MUMPS path as one collective call: what mumps_cholesky.cc and
// spatial_cut.cc send between ranks. Includes mpi.h, so only those two files include it.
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

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_EXCHANGE_H_
