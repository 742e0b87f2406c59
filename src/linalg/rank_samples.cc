#include "levgp/linalg/rank_samples.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <utility>

#include "levgp/linalg/rank_tasks.h"

namespace levgp {
namespace {

struct Store {
  std::map<int, RankBlock> blocks;
  int next_handle = 1;
};

Store& TheStore() {
  static Store store;
  return store;
}

const RankBlock& BlockOf(long long handle) {
  static const RankBlock kNone;
  const RankBlock* block = FindRankBlock(static_cast<int>(handle));
  return block != nullptr ? *block : kNone;
}

// Drops the blocks of the handle rank 0 broadcasts.
void DropTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  TheStore().blocks.erase(static_cast<int>(handle));
}

// Doubles as unsigned keys in the same order (negative ones reversed below the positive ones).
std::uint64_t Key(double value) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &value, sizeof(bits));
  constexpr std::uint64_t kSign = 1ULL << 63;
  return (bits & kSign) != 0 ? ~bits : bits | kSign;
}

double FromKey(std::uint64_t key) {
  constexpr std::uint64_t kSign = 1ULL << 63;
  const std::uint64_t bits = (key & kSign) != 0 ? key & ~kSign : ~key;
  double value = 0.0;
  std::memcpy(&value, &bits, sizeof(value));
  return value;
}

// The k-th smallest of every output over all ranks, exactly: bisection on the keys, one sum of
// counts per halving (64 per output), so that no rank sees another's values.
std::vector<double> OrderStatistics(long long handle, long long k) {
  const RankBlock& block = BlockOf(handle);
  std::vector<double> result;
  for (int o = 0; o < block.outputs; ++o) {
    std::vector<std::uint64_t> keys(static_cast<size_t>(block.rows()));
    for (int r = 0; r < block.rows(); ++r)
      keys[r] = Key(block.values[static_cast<size_t>(r) * block.outputs + o]);
    std::sort(keys.begin(), keys.end());
    // The smallest key with more than k values at or below it.
    std::uint64_t low = 0, high = ~0ULL;
    while (low < high) {
      const std::uint64_t middle = low + (high - low) / 2;
      const long long at_or_below =
          std::upper_bound(keys.begin(), keys.end(), middle) - keys.begin();
      if (SumOverRanks(at_or_below) > k)
        high = middle;
      else
        low = middle + 1;
    }
    result.push_back(FromKey(low));
  }
  return result;
}

void OrderTask() {
  long long handle = 0, k = 0;
  BroadcastValue(&handle);
  BroadcastValue(&k);
  OrderStatistics(handle, k);
}

// Both OutputVariances end here, so the fallback for too few samples is written once.
double PooledVariance(double squares, double n, int outputs) {
  if (n < 2.0) return 1.0;
  const double variance = squares / ((n - 1.0) * outputs);
  return variance > 0.0 && std::isfinite(variance) ? variance : 1.0;
}

// OutputVariance's formula over the ranks: the outputs minus rank 0's offset.
double Variance(long long handle, std::vector<double> offset) {
  const RankBlock& block = BlockOf(handle);
  const int m = block.outputs;
  long long width = static_cast<long long>(offset.size());
  BroadcastValue(&width);
  offset.resize(static_cast<size_t>(width));
  for (double& value : offset) BroadcastDouble(&value);
  const double n = static_cast<double>(SumOverRanks(static_cast<long long>(block.rows())));
  std::vector<double> sums(static_cast<size_t>(m), 0.0);
  for (int r = 0; r < block.rows(); ++r)
    for (int o = 0; o < m; ++o) sums[o] += block.values[static_cast<size_t>(r) * m + o] - offset[o];
  double squares = 0.0;
  for (int o = 0; o < m; ++o) {
    const double mean = SumOverRanks(sums[o]) / n;
    double part = 0.0;
    for (int r = 0; r < block.rows(); ++r) {
      const double deviation = block.values[static_cast<size_t>(r) * m + o] - offset[o] - mean;
      part += deviation * deviation;
    }
    squares += SumOverRanks(part);
  }
  return PooledVariance(squares, n, m);
}

void VarianceTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  Variance(handle, {});
}

constexpr int kDropTask = 1;
constexpr int kOrderTask = 4;
constexpr int kVarianceTask = 5;
[[maybe_unused]] const bool kRegistered = (RegisterRankTask(kDropTask, &DropTask),
                                           RegisterRankTask(kOrderTask, &OrderTask),
                                           RegisterRankTask(kVarianceTask, &VarianceTask), true);

}  // namespace

int StoreRankBlock(RankBlock block) {
  Store& store = TheStore();
  const int handle = store.next_handle++;  // every rank counts alike
  store.blocks[handle] = std::move(block);
  return handle;
}

const RankBlock* FindRankBlock(int handle) {
  const auto found = TheStore().blocks.find(handle);
  return found == TheStore().blocks.end() ? nullptr : &found->second;
}

void DropRankSamples(int handle) {
  StartRankTask(kDropTask);
  long long value = handle;
  BroadcastValue(&value);
  TheStore().blocks.erase(handle);
}

std::vector<double> OutputOrderStatistics(const RankSamples& samples, long long k) {
  StartRankTask(kOrderTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  BroadcastValue(&k);
  return OrderStatistics(handle, k);
}

double OutputVariance(const RankSamples& samples, const Eigen::RowVectorXd& offset) {
  StartRankTask(kVarianceTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  return Variance(handle, std::vector<double>(offset.data(), offset.data() + offset.size()));
}

double OutputVariance(const Eigen::MatrixXd& outputs) {
  if (outputs.rows() < 2) return 1.0;
  const Eigen::RowVectorXd mean = outputs.colwise().mean();
  return PooledVariance((outputs.rowwise() - mean).array().square().sum(),
                        static_cast<double>(outputs.rows()), static_cast<int>(outputs.cols()));
}

}  // namespace levgp
