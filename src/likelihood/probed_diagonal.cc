#include "levgp/likelihood/probed_diagonal.h"

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <random>
#include <stdexcept>

#include "kernels/morton_order.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/distributed_factorization.h"
#include "linalg/probe_signs.h"

namespace levgp {

namespace {

// Greedy colouring in a spatially coherent order needs fewer colours than in the rows' own order,
// which for a user's file is often random: on 10^5 uniform 2-D points at 3 support radii (30
// neighbours), 135 colours instead of 153 (scripts/probe_accuracy.py).
std::vector<int> ZOrder(const Eigen::MatrixXd& points) {
  const Eigen::RowVectorXd low = points.colwise().minCoeff();
  return internal::MortonOrder(points, low, points.colwise().maxCoeff() - low);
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

// Rademacher signs, one per row, from the seed (the ranks draw the same: probe_signs.h).
Eigen::VectorXd ProbeSigns(int n, const ProbingOptions& options) {
  if (options.block < 1) throw std::invalid_argument("ProbedInverseDiagonal: block must be >= 1");
  Eigen::VectorXd sign(n);
  for (int i = 0; i < n; ++i) sign[i] = internal::RowSign(options.seed, i);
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
  DistributedFactorization* ranks = factorization->distributed();
  if (ranks == nullptr) {
    if (error) *error = "this factorisation is given K: it does not assemble it from points";
    return false;
  }
  const int n = static_cast<int>(colouring.colour.size());
  return ranks->ProbeDiagonalOnRows(colouring.colour, colouring.colours, ProbeSigns(n, options),
                                    options.block, should_stop, error);
}

}  // namespace levgp
