#include "levgp/likelihood/probed_diagonal.h"

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <random>
#include <stdexcept>

#include "levgp/kernels/neighbor_search.h"

namespace levgp {

namespace {

// Rows in the order of their Morton (Z-order) codes over the bounding box. Greedy colouring in a
// spatially coherent order needs fewer colours than in the rows' own order, which for a user's
// file is often random: on 10^5 uniform 2-D points at 3 support radii (30 neighbours), 135
// colours instead of 153 (scripts/probe_accuracy.py). Ties keep the rows' order, so the result
// is deterministic.
std::vector<int> ZOrder(const Eigen::MatrixXd& points) {
  const int n = static_cast<int>(points.rows());
  const int d = static_cast<int>(points.cols());
  const int bits = std::max(1, std::min(21, 63 / std::max(d, 1)));
  const Eigen::RowVectorXd low = points.colwise().minCoeff();
  const Eigen::RowVectorXd span = points.colwise().maxCoeff() - low;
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

}  // namespace

DistanceColouring ColourByDistance(const Eigen::MatrixXd& points, double distance, int threads) {
  const int n = static_cast<int>(points.rows());
  DistanceColouring result;
  result.colour.assign(n, -1);
  if (n == 0) return result;
  if (!(distance > 0.0)) throw std::invalid_argument("ColourByDistance: distance must be > 0");
  if (!points.allFinite()) throw std::invalid_argument("ColourByDistance: non-finite point");
  const RadiusSearch search(points);
  const std::vector<int> order = ZOrder(points);
  // The searches run in parallel per batch; the greedy choice after them is sequential, since
  // each row takes the smallest colour its already coloured neighbours leave free.
  constexpr int kBatch = 16384;
  std::vector<int> seen;  // seen[c] == i + 1: colour c is taken near row i
  Eigen::MatrixXd queries;
  for (int begin = 0; begin < n; begin += kBatch) {
    const int count = std::min(kBatch, n - begin);
    queries.resize(count, points.cols());
    for (int q = 0; q < count; ++q) queries.row(q) = points.row(order[begin + q]);
    const SparseMatrix near = search.Cross(queries, distance, threads);
    for (int q = 0; q < count; ++q) {
      const int i = order[begin + q];
      for (SparseMatrix::InnerIterator it(near, q); it; ++it) {
        const int c = result.colour[it.row()];
        if (c >= 0) seen[c] = i + 1;
      }
      int c = 0;
      while (c < result.colours && seen[c] == i + 1) ++c;
      if (c == result.colours) {
        ++result.colours;
        seen.push_back(0);
      }
      result.colour[i] = c;
    }
  }
  return result;
}

namespace {

// Rademacher signs, one per row, from the seed.
Eigen::VectorXd ProbeSigns(int n, const ProbingOptions& options) {
  if (options.block < 1) throw std::invalid_argument("ProbedInverseDiagonal: block must be >= 1");
  std::mt19937_64 rng(options.seed);
  Eigen::VectorXd sign(n);
  for (int i = 0; i < n; ++i) sign[i] = (rng() >> 63) != 0 ? 1.0 : -1.0;
  return sign;
}

}  // namespace

Eigen::VectorXd ProbedInverseDiagonal(const Factorization& factorization,
                                      const DistanceColouring& colouring,
                                      const ProbingOptions& options,
                                      const std::function<bool()>& should_stop) {
  const int n = static_cast<int>(colouring.colour.size());
  return factorization.ProbeDiagonal(colouring.colour, colouring.colours, ProbeSigns(n, options),
                                     options.block, should_stop);
}

bool ProbedInverseDiagonalOnRows(Factorization* factorization, const DistanceColouring& colouring,
                                 const ProbingOptions& options,
                                 const std::function<bool()>& should_stop, std::string* error) {
  const int n = static_cast<int>(colouring.colour.size());
  return factorization->ProbeDiagonalOnRows(colouring.colour, colouring.colours,
                                            ProbeSigns(n, options), options.block, should_stop,
                                            error);
}

}  // namespace levgp
