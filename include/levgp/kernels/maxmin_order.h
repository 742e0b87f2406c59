// The ordering and the conditioning sets of the nearest-neighbour (Vecchia) approximation
// (Vecchia 1988; Datta et al. 2016; Guinness 2018): sample p of an ordering is conditioned on its
// m nearest samples among those ordered before it, so that the joint density is the product of n
// small Gaussian conditionals.
#ifndef LEVGP_KERNELS_MAXMIN_ORDER_H_
#define LEVGP_KERNELS_MAXMIN_ORDER_H_

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// How the samples are ordered before each is conditioned on its nearest predecessors.
enum class VecchiaOrdering {
  /// Max-min: each next sample is the one farthest from all chosen so far (Guinness 2018), so early
  /// samples cover the domain coarsely and late ones see close neighbours: the ordering whose
  /// approximation of the likelihood was most accurate in Guinness's comparisons.
  kMaxMin,
  kRandom,  ///< A seeded random permutation.
  kGiven,   ///< The samples' own order (tests; data already ordered).
};
LEVGP_EXPORT const char* ToString(VecchiaOrdering ordering);
/// Accepts "maxmin", "random" and "given".
LEVGP_EXPORT bool FromString(const std::string& text, VecchiaOrdering* ordering);

/// The max-min ordering of the rows of `points` (n x d, already in the kernel's scaled units):
/// the first is the row nearest the centroid, each next the row whose distance to the chosen set
/// is largest (ties to the lower row). Exact; O(n log n) on spread points (a k-d tree's ball
/// around each new row, with the radius its own distance, holds every row it moves closer).
LEVGP_EXPORT std::vector<int> MaxMinOrder(const Eigen::MatrixXd& points);

/// `order` of the rows for `ordering` (seed: kRandom's).
LEVGP_EXPORT std::vector<int> OrderSamples(const Eigen::MatrixXd& points, VecchiaOrdering ordering,
                                           std::uint64_t seed);

/// The conditioning sets: for position p of the ordering, the rows of its neighbours (all earlier
/// in the ordering), as compressed rows: members[offsets[p] .. offsets[p + 1]).
struct LEVGP_EXPORT NeighbourSets {
  std::vector<int> order;             ///< Row of each position.
  std::vector<std::int64_t> offsets;  ///< n + 1.
  std::vector<int> members;           ///< Rows, in increasing position.
  int size(int p) const { return static_cast<int>(offsets[p + 1] - offsets[p]); }
  const int* begin(int p) const { return members.data() + offsets[p]; }
  int num_samples() const { return static_cast<int>(order.size()); }
};

/// For every position p of `order`, the min(p, neighbours) rows nearest to row order[p] among
/// order[0 .. p) (Euclidean in `points`; ties to the earlier position). Exact: a k-d tree over each
/// doubling prefix of the ordering is asked for more candidates until enough earlier ones are
/// found. OpenMP over positions (threads 0: the OpenMP default); the result does not depend on
/// them.
LEVGP_EXPORT NeighbourSets NearestPreviousNeighbours(const Eigen::MatrixXd& points,
                                                     std::vector<int> order, int neighbours,
                                                     int threads = 0);

}  // namespace levgp

#endif  // LEVGP_KERNELS_MAXMIN_ORDER_H_
