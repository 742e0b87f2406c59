// Private: the robust start's local spread statistic over a sample's nearest neighbours
// (LocalSpread in robust_start.cc), shared with MUMPS's ranks, which compute it where the rows
// live (src/likelihood/rank_passes/neighbour_medians.cc).
#ifndef LEVGP_SRC_KERNELS_NEIGHBOUR_MEDIAN_H_
#define LEVGP_SRC_KERNELS_NEIGHBOUR_MEDIAN_H_

#include <algorithm>
#include <limits>
#include <vector>

namespace levgp {
namespace internal {

/// The upper median (the element at size / 2) of value(p) over the `count` neighbours p whose
/// flagged(p) holds, or NaN when fewer than a quarter of them are flagged. *scratch is reused.
template <typename Flagged, typename Value>
double FlaggedNeighbourMedian(int count, const Flagged& flagged, const Value& value,
                              std::vector<double>* scratch) {
  scratch->clear();
  for (int p = 0; p < count; ++p)
    if (flagged(p)) scratch->push_back(value(p));
  if (scratch->empty() || 4 * scratch->size() < static_cast<size_t>(count))
    return std::numeric_limits<double>::quiet_NaN();
  std::nth_element(scratch->begin(), scratch->begin() + scratch->size() / 2, scratch->end());
  return (*scratch)[scratch->size() / 2];
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_NEIGHBOUR_MEDIAN_H_
