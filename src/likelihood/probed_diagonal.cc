#include "levgp/likelihood/probed_diagonal.h"

#include <algorithm>
#include <random>
#include <stdexcept>

#include "levgp/kernels/neighbor_search.h"

namespace levgp {

DistanceColouring ColourByDistance(const Eigen::MatrixXd& points, double distance, int threads) {
  const int n = static_cast<int>(points.rows());
  DistanceColouring result;
  result.colour.assign(n, -1);
  if (n == 0) return result;
  if (!(distance > 0.0)) throw std::invalid_argument("ColourByDistance: distance must be > 0");
  const RadiusSearch search(points);
  // The searches run in parallel per batch; the greedy choice after them is sequential, since
  // each row takes the smallest colour its already coloured neighbours leave free.
  constexpr int kBatch = 16384;
  std::vector<int> seen;  // seen[c] == i + 1: colour c is taken near row i
  for (int begin = 0; begin < n; begin += kBatch) {
    const int count = std::min(kBatch, n - begin);
    const SparseMatrix near = search.Cross(points.middleRows(begin, count), distance, threads);
    for (int q = 0; q < count; ++q) {
      const int i = begin + q;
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

Eigen::VectorXd ProbedInverseDiagonal(const Factorization& factorization,
                                      const DistanceColouring& colouring,
                                      const ProbingOptions& options,
                                      const std::function<bool()>& should_stop) {
  const int n = static_cast<int>(colouring.colour.size());
  if (options.block < 1) throw std::invalid_argument("ProbedInverseDiagonal: block must be >= 1");
  std::mt19937_64 rng(options.seed);
  Eigen::VectorXd sign(n);
  for (int i = 0; i < n; ++i) sign[i] = (rng() >> 63) != 0 ? 1.0 : -1.0;
  Eigen::VectorXd diagonal(n);
  for (int first = 0; first < colouring.colours; first += options.block) {
    if (should_stop && should_stop()) return Eigen::VectorXd();
    const int width = std::min(options.block, colouring.colours - first);
    Eigen::MatrixXd probes = Eigen::MatrixXd::Zero(n, width);
    for (int i = 0; i < n; ++i) {
      const int c = colouring.colour[i] - first;
      if (c >= 0 && c < width) probes(i, c) = sign[i];
    }
    const Eigen::MatrixXd solved = factorization.Solve(probes);
    for (int i = 0; i < n; ++i) {
      const int c = colouring.colour[i] - first;
      if (c >= 0 && c < width) diagonal[i] = sign[i] * solved(i, c);
    }
  }
  return diagonal;
}

}  // namespace levgp
