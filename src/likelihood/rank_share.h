// Private: what the nearest-neighbour likelihood and predictor send to the ranks of an MpiSession
// when each rank computes a share of the samples (rank_tasks.h). Every function is a collective:
// rank 0's value arrives on every rank, and every rank calls them in the same order.
#ifndef LEVGP_SRC_LIKELIHOOD_RANK_SHARE_H_
#define LEVGP_SRC_LIKELIHOOD_RANK_SHARE_H_

#include <Eigen/Core>
#include <mutex>
#include <utility>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/linalg/rank_tasks.h"

namespace levgp {
namespace internal {

/// Held by rank 0 around each likelihood evaluation or prediction it spreads over the ranks.
inline std::mutex& RankShareMutex() {
  static std::mutex mutex;
  return mutex;
}

/// Rank 0's matrix on every rank.
inline void BroadcastMatrix(Eigen::MatrixXd* matrix) {
  const bool root = RankIndex() == 0;
  std::vector<double> values;
  if (root) {
    values.assign(matrix->data(), matrix->data() + matrix->size());
    values.push_back(static_cast<double>(matrix->rows()));
  }
  BroadcastDoubles(&values);
  if (root) return;
  const auto rows = static_cast<Eigen::Index>(values.back());
  values.pop_back();
  *matrix =
      Eigen::Map<const Eigen::MatrixXd>(values.data(), rows, rows == 0 ? 0 : values.size() / rows);
}

inline void BroadcastVector(Eigen::VectorXd* vector) {
  std::vector<double> values(vector->data(), vector->data() + vector->size());
  BroadcastDoubles(&values);
  *vector = Eigen::Map<const Eigen::VectorXd>(values.data(), values.size());
}

/// Rank 0's kernel on every rank, every hyperparameter to the bit (not through its logarithm).
inline void BroadcastKernel(Kernel* kernel) {
  std::vector<int> kind = {static_cast<int>(kernel->type()), kernel->smoothness()};
  BroadcastInts(&kind);
  std::vector<double> values = {
      kernel->signal_variance(),
      kernel->IsCompact() ? kernel->support_radius() : kernel->length_scale2(),
      kernel->noise_variance()};
  values.insert(values.end(), kernel->input_scales().begin(), kernel->input_scales().end());
  BroadcastDoubles(&values);
  *kernel = Kernel::Of(static_cast<KernelType>(kind[0]), values[0], values[1], values[2], kind[1]);
  kernel->set_input_scales(std::vector<double>(values.begin() + 3, values.end()));
}

/// This rank's part [first, last) of `count` items: contiguous, in rank order, near-equal sizes.
inline std::pair<int, int> RankShare(int count) {
  const long long rank = RankIndex(), ranks = RankCount();
  return {static_cast<int>(count * rank / ranks), static_cast<int>(count * (rank + 1) / ranks)};
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LIKELIHOOD_RANK_SHARE_H_
