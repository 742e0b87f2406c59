// Rows in the order of their Morton (Z-order) codes over a bounding box: the order in which the
// probes' greedy colouring visits the rows, on one process (likelihood/probed_diagonal.cc) and on
// the MUMPS ranks (linalg/rank_colouring.cc), which must agree.
#ifndef LEVGP_SRC_KERNELS_MORTON_ORDER_H_
#define LEVGP_SRC_KERNELS_MORTON_ORDER_H_

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <vector>

namespace levgp {
namespace internal {

/// The rows of `points` (n x d) sorted by their Morton codes in the box [low, low + span]; ties
/// keep the rows' order, so the result is deterministic.
inline std::vector<int> MortonOrder(const Eigen::MatrixXd& points, const Eigen::RowVectorXd& low,
                                    const Eigen::RowVectorXd& span) {
  const int n = static_cast<int>(points.rows());
  const int d = static_cast<int>(points.cols());
  const int bits = std::max(1, std::min(21, 63 / std::max(d, 1)));
  const double cells = static_cast<double>((std::uint64_t{1} << bits) - 1);
  std::vector<std::uint64_t> code(n, 0);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < d; ++k) {
      const double t = span[k] > 0.0 ? (points(i, k) - low[k]) / span[k] : 0.0;
      const auto q = static_cast<std::uint64_t>(std::min(std::max(t, 0.0), 1.0) * cells);
      for (int b = 0; b < bits; ++b) code[i] |= ((q >> b) & 1u) << (b * d + k);
    }
  }
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&code](int a, int b) { return code[a] < code[b]; });
  return order;
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_MORTON_ORDER_H_
