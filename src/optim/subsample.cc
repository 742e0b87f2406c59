#include "optim/subsample.h"

#include <algorithm>
#include <numeric>
#include <random>

namespace levgp {
namespace internal {

std::vector<int> SeededSubsample(int n, int size, std::uint64_t seed) {
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  order.resize(std::min(n, size));
  std::sort(order.begin(), order.end());
  return order;
}

Eigen::MatrixXd SelectRows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), m.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(static_cast<Eigen::Index>(r)) = m.row(rows[r]);
  return out;
}

void CapRadiusByAllSamples(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                           HyperparameterFit::Options* options) {
  if (kernel.IsCompact() && options->max_support_radius <= 0.0 &&
      options->max_mean_neighbours > 0.0) {
    options->max_support_radius =
        std::max(RadiusForNeighbours(inputs, kernel, options->max_mean_neighbours),
                 kernel.support_radius());
  }
}

}  // namespace internal
}  // namespace levgp
