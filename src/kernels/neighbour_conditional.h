// Private: what the neighbours of one sample in one block say of it, the sparse path's local
// predictive (Factorization::ConditionOnNeighbours). One function for the process that holds B and
// for every MPI rank that holds its own rows of it, so that both give the same numbers bit for bit.
#ifndef LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_
#define LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_

#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "levgp/kernels/kernel.h"

namespace levgp {
namespace internal {

/// Reused between rows: one per thread.
struct NeighbourScratch {
  std::vector<int> members;
  std::vector<double> cross;
  Eigen::MatrixXd local;
};

/// Row k of B: its `count` neighbours (ids ascending, k itself among them) with their entries
/// B_kj. N = {j != k : in_block(j)}. Writes sum_{j in N} B_kj weight(j, o) into mean[o] (o < m),
/// B_kk into *prior and, when explained is not null, c^T (B_NN + noise I)^-1 c with c = B_Nk into
/// *explained (0 when N is empty). point(j): j's coordinates, d of them, as Kernel::Evaluate reads.
template <typename InBlock, typename Weight, typename Point>
void ConditionRow(const Kernel& kernel, int d, double noise, int k, const int* neighbours,
                  const double* values, int count, const InBlock& in_block, const Weight& weight,
                  int m, const Point& point, double* mean, double* prior, double* explained,
                  NeighbourScratch* scratch) {
  scratch->members.clear();
  scratch->cross.clear();
  for (int o = 0; o < m; ++o) mean[o] = 0.0;
  *prior = 0.0;
  for (int e = 0; e < count; ++e) {
    const int j = neighbours[e];
    if (j == k) {
      *prior = values[e];
    } else if (in_block(j)) {
      scratch->members.push_back(j);
      scratch->cross.push_back(values[e]);
      for (int o = 0; o < m; ++o) mean[o] += values[e] * weight(j, o);
    }
  }
  if (!explained) return;
  const int s = static_cast<int>(scratch->members.size());
  *explained = 0.0;
  if (s == 0) return;
  Eigen::MatrixXd& local = scratch->local;
  local.resize(s, s);
  for (int p = 0; p < s; ++p) {
    for (int q = 0; q <= p; ++q) {
      local(p, q) = local(q, p) =
          kernel.Evaluate(point(scratch->members[p]), point(scratch->members[q]), d);
    }
    local(p, p) += noise;
  }
  const Eigen::Map<const Eigen::VectorXd> c(scratch->cross.data(), s);
  *explained = c.dot(Eigen::LLT<Eigen::MatrixXd>(local).solve(c));
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_
