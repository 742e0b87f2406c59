// Private: the sampled pairs behind every cheap estimate of a kernel matrix's pattern (storage
// choice, memory estimate, radius for a neighbour count), so that all of them look at the same
// pairs.
#ifndef LEVGP_SRC_KERNELS_SAMPLED_PAIRS_H_
#define LEVGP_SRC_KERNELS_SAMPLED_PAIRS_H_

#include <algorithm>

namespace levgp {
namespace internal {

/// The samples the pairs are drawn from: every stride-th of n, about 200.
inline long long SampledPairStride(long long n) { return std::max(1LL, n / 200); }

/// Calls visit(a, b) for the pairs of every stride-th sample, at most about 200 x 200 pairs of n
/// samples, a == b included (callers that want distinct pairs skip it).
template <typename Visit>
void ForEachSampledPair(int n, const Visit& visit) {
  const int stride = static_cast<int>(SampledPairStride(n));
  for (int a = 0; a < n; a += stride)
    for (int b = 0; b < n; b += stride) visit(a, b);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_SAMPLED_PAIRS_H_
