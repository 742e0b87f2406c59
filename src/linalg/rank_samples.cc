#include "levgp/linalg/rank_samples.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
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

// The k-th smallest of every output (minus offset, and as |... - centre| when centre is given)
// over all ranks, exactly: bisection on the keys, one sum of counts per halving (64 per output),
// so that no rank sees another's values.
std::vector<double> OrderStatistics(long long handle, long long k, std::vector<double> offset,
                                    std::vector<double> centre) {
  BroadcastValue(&k);
  BroadcastDoubles(&offset);
  BroadcastDoubles(&centre);
  const RankBlock& block = BlockOf(handle);
  std::vector<double> result;
  for (int o = 0; o < block.outputs; ++o) {
    std::vector<std::uint64_t> keys(static_cast<size_t>(block.rows()));
    for (int r = 0; r < block.rows(); ++r) {
      double value = block.values[static_cast<size_t>(r) * block.outputs + o];
      if (!offset.empty()) value -= offset[o];
      if (!centre.empty()) value = std::abs(value - centre[o]);
      keys[r] = Key(value);
    }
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
  long long handle = 0;
  BroadcastValue(&handle);
  OrderStatistics(handle, 0, {}, {});
}

// Both OutputVariances end here, so the fallback for too few samples is written once.
double PooledVariance(double squares, double n, int outputs) {
  if (n < 2.0) return 1.0;
  const double variance = squares / ((n - 1.0) * outputs);
  return variance > 0.0 && std::isfinite(variance) ? variance : 1.0;
}

// Per output, the squared deviations of the outputs minus rank 0's offset from their mean over
// all ranks: OutputVariance's sums.
std::vector<double> SquaredDeviations(long long handle, std::vector<double> offset) {
  BroadcastDoubles(&offset);
  const RankBlock& block = BlockOf(handle);
  const int m = block.outputs;
  offset.resize(static_cast<size_t>(m), 0.0);
  const double n = static_cast<double>(SumOverRanks(static_cast<long long>(block.rows())));
  std::vector<double> sums(static_cast<size_t>(m), 0.0);
  for (int r = 0; r < block.rows(); ++r)
    for (int o = 0; o < m; ++o) sums[o] += block.values[static_cast<size_t>(r) * m + o] - offset[o];
  std::vector<double> squares(static_cast<size_t>(m), 0.0);
  for (int o = 0; o < m; ++o) {
    const double mean = SumOverRanks(sums[o]) / n;
    double part = 0.0;
    for (int r = 0; r < block.rows(); ++r) {
      const double deviation = block.values[static_cast<size_t>(r) * m + o] - offset[o] - mean;
      part += deviation * deviation;
    }
    squares[o] = SumOverRanks(part);
  }
  return squares;
}

void VarianceTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  SquaredDeviations(handle, {});
}

// Rows (sorted file rows, as doubles) of the block: inputs then outputs per row, gathered in rank
// order, which is file order.
std::vector<double> Rows(long long handle, std::vector<double> rows) {
  BroadcastDoubles(&rows);
  const RankBlock& block = BlockOf(handle);
  const long long begin = block.first_row, end = block.first_row + block.rows();
  std::vector<double> mine;
  const auto first = std::lower_bound(rows.begin(), rows.end(), static_cast<double>(begin));
  for (auto it = first; it != rows.end() && *it < static_cast<double>(end); ++it) {
    const size_t r = static_cast<size_t>(static_cast<long long>(*it) - begin);
    mine.insert(mine.end(), block.inputs.begin() + r * block.dims,
                block.inputs.begin() + (r + 1) * block.dims);
    mine.insert(mine.end(), block.values.begin() + r * block.outputs,
                block.values.begin() + (r + 1) * block.outputs);
  }
  return GatherValues(mine);
}

void RowsTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  Rows(handle, {});
}

// Per rank: whether it holds rows, then each input's smallest and largest value.
std::vector<double> Bounds(long long handle) {
  const RankBlock& block = BlockOf(handle);
  std::vector<double> mine(1 + 2 * static_cast<size_t>(block.dims), 0.0);
  mine[0] = block.rows() > 0 ? 1.0 : 0.0;
  for (int c = 0; c < block.dims; ++c) {
    double low = std::numeric_limits<double>::infinity(), high = -low;
    for (int r = 0; r < block.rows(); ++r) {
      const double value = block.inputs[static_cast<size_t>(r) * block.dims + c];
      low = std::min(low, value);
      high = std::max(high, value);
    }
    mine[1 + 2 * c] = low;
    mine[2 + 2 * c] = high;
  }
  return GatherValues(mine);
}

void BoundsTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  Bounds(handle);
}

// The squared distance of row r of the block, its inputs divided by `scales` as ScaledInputs
// divides them, from `point` (already scaled), summed coordinate by coordinate as the k-d tree
// and RadiusSearch::Cross sum it, so that orders and counts are theirs.
double ScaledSquaredDistance(const RankBlock& block, int r, const double* point,
                             const double* scales) {
  const int d = block.dims;
  double squared = 0.0;
  for (int c = 0; c < d; ++c) {
    const double delta = block.inputs[static_cast<size_t>(r) * d + c] / scales[c] - point[c];
    squared += delta * delta;
  }
  return squared;
}

// `scales`, or ones when it is empty (no input scales).
std::vector<double> ScalesOrOnes(const std::vector<double>& scales, int d) {
  return scales.empty() ? std::vector<double>(static_cast<size_t>(d), 1.0) : scales;
}

// Each rank's k nearest rows to the query (squared distance, file row; the query's first
// `dims` values, then the scales, k and the excluded row), gathered as pairs.
std::vector<double> Nearest(long long handle, std::vector<double> query) {
  BroadcastDoubles(&query);
  const RankBlock& block = BlockOf(handle);
  const int d = block.dims;
  if (d == 0) return GatherValues({});
  const size_t k = static_cast<size_t>(query[2 * d]);
  const long long exclude = static_cast<long long>(query[2 * d + 1]);
  std::vector<std::pair<double, long long>> candidates;  // ties go to the lower row
  candidates.reserve(static_cast<size_t>(block.rows()));
  for (int r = 0; r < block.rows(); ++r) {
    const long long row = block.first_row + r;
    if (row != exclude)
      candidates.emplace_back(ScaledSquaredDistance(block, r, &query[0], &query[d]), row);
  }
  const size_t keep = std::min(k, candidates.size());
  std::partial_sort(candidates.begin(), candidates.begin() + keep, candidates.end());
  std::vector<double> mine;
  for (size_t p = 0; p < keep; ++p) {
    mine.push_back(candidates[p].first);
    mine.push_back(static_cast<double>(candidates[p].second));
  }
  return GatherValues(mine);
}

void NearestTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  Nearest(handle, {});
}

// Per query (the first `dims` values of each of its rows: already divided by the scales, which
// follow; then the radius), this rank's samples closer than the radius: RadiusSearch::Cross's
// test.
std::vector<double> Within(long long handle, std::vector<double> query) {
  BroadcastDoubles(&query);
  const RankBlock& block = BlockOf(handle);
  const int d = block.dims;
  if (d == 0 || query.empty()) return GatherValues({});
  const double radius = query.back();
  const size_t count = (query.size() - 1 - d) / d;  // queries, then d scales, then the radius
  const double* scales = &query[count * d];
  std::vector<double> counts(count, 0.0);
  for (size_t q = 0; q < count; ++q)
    for (int r = 0; r < block.rows(); ++r)
      if (std::sqrt(ScaledSquaredDistance(block, r, &query[q * d], scales)) / radius < 1.0)
        counts[q] += 1.0;
  return GatherValues(counts);
}

void WithinTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  Within(handle, {});
}

constexpr int kDropTask = 1;
constexpr int kOrderTask = 4;
constexpr int kVarianceTask = 5;
constexpr int kRowsTask = 8;
constexpr int kBoundsTask = 9;
constexpr int kNearestTask = 10;
constexpr int kWithinTask = 12;
[[maybe_unused]] const bool kRegistered =
    (RegisterRankTask(kDropTask, &DropTask), RegisterRankTask(kOrderTask, &OrderTask),
     RegisterRankTask(kVarianceTask, &VarianceTask), RegisterRankTask(kRowsTask, &RowsTask),
     RegisterRankTask(kBoundsTask, &BoundsTask), RegisterRankTask(kNearestTask, &NearestTask),
     RegisterRankTask(kWithinTask, &WithinTask), true);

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
  return OutputOrderStatistics(samples, k, {}, {});
}

std::vector<double> OutputOrderStatistics(const RankSamples& samples, long long k,
                                          const std::vector<double>& offset,
                                          const std::vector<double>& centre) {
  StartRankTask(kOrderTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  return OrderStatistics(handle, k, offset, centre);
}

std::vector<double> OutputSquaredDeviations(const RankSamples& samples,
                                            const Eigen::RowVectorXd& offset) {
  StartRankTask(kVarianceTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  return SquaredDeviations(handle,
                           std::vector<double>(offset.data(), offset.data() + offset.size()));
}

double OutputVariance(const RankSamples& samples, const Eigen::RowVectorXd& offset) {
  double squares = 0.0;
  for (double part : OutputSquaredDeviations(samples, offset)) squares += part;
  return PooledVariance(squares, static_cast<double>(samples.n), samples.outputs);
}

double OutputVariance(const Eigen::MatrixXd& outputs) {
  if (outputs.rows() < 2) return 1.0;
  const Eigen::RowVectorXd mean = outputs.colwise().mean();
  return PooledVariance((outputs.rowwise() - mean).array().square().sum(),
                        static_cast<double>(outputs.rows()), static_cast<int>(outputs.cols()));
}

void GatherRankRows(const RankSamples& samples, const std::vector<long long>& rows,
                    Eigen::MatrixXd* inputs, Eigen::MatrixXd* outputs) {
  StartRankTask(kRowsTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  const std::vector<double> all = Rows(handle, std::vector<double>(rows.begin(), rows.end()));
  const int d = samples.dims, m = samples.outputs;
  const Eigen::Index count = static_cast<Eigen::Index>(all.size() / std::max(d + m, 1));
  inputs->resize(count, d);
  outputs->resize(count, m);
  for (Eigen::Index r = 0; r < count; ++r) {
    const double* row = &all[static_cast<size_t>(r) * (d + m)];
    for (int c = 0; c < d; ++c) (*inputs)(r, c) = row[c];
    for (int o = 0; o < m; ++o) (*outputs)(r, o) = row[d + o];
  }
}

void InputBounds(const RankSamples& samples, Eigen::RowVectorXd* lower, Eigen::RowVectorXd* upper) {
  StartRankTask(kBoundsTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  const std::vector<double> all = Bounds(handle);
  const int d = samples.dims;
  lower->setConstant(d, std::numeric_limits<double>::infinity());
  upper->setConstant(d, -std::numeric_limits<double>::infinity());
  const size_t width = 1 + 2 * static_cast<size_t>(d);
  for (size_t at = 0; at + width <= all.size(); at += width) {
    if (all[at] == 0.0) continue;  // a rank without rows
    for (int c = 0; c < d; ++c) {
      (*lower)[c] = std::min((*lower)[c], all[at + 1 + 2 * c]);
      (*upper)[c] = std::max((*upper)[c], all[at + 2 + 2 * c]);
    }
  }
}

std::vector<long long> NearestSamples(const RankSamples& samples, const Eigen::RowVectorXd& point,
                                      const std::vector<double>& scales, int k, long long exclude) {
  StartRankTask(kNearestTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  const int d = samples.dims;
  const std::vector<double> scale = ScalesOrOnes(scales, d);
  std::vector<double> query;
  for (int c = 0; c < d; ++c) query.push_back(point[c] / scale[c]);
  query.insert(query.end(), scale.begin(), scale.end());
  query.push_back(k);
  query.push_back(static_cast<double>(exclude));
  const std::vector<double> all = Nearest(handle, query);
  std::vector<std::pair<double, long long>> candidates;
  for (size_t at = 0; at + 1 < all.size(); at += 2)
    candidates.emplace_back(all[at], static_cast<long long>(all[at + 1]));
  const size_t keep = std::min(static_cast<size_t>(std::max(k, 0)), candidates.size());
  std::partial_sort(candidates.begin(), candidates.begin() + keep, candidates.end());
  std::vector<long long> nearest(keep);
  for (size_t p = 0; p < keep; ++p) nearest[p] = candidates[p].second;
  return nearest;
}

std::vector<long long> CountWithin(const RankSamples& samples, const Eigen::MatrixXd& queries,
                                   const std::vector<double>& scales, double radius) {
  StartRankTask(kWithinTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  const int d = samples.dims;
  const std::vector<double> scale = ScalesOrOnes(scales, d);
  std::vector<double> query;
  for (Eigen::Index q = 0; q < queries.rows(); ++q)
    for (int c = 0; c < d; ++c) query.push_back(queries(q, c) / scale[c]);
  query.insert(query.end(), scale.begin(), scale.end());
  query.push_back(radius);
  const std::vector<double> all = Within(handle, query);
  std::vector<long long> counts(static_cast<size_t>(queries.rows()), 0);
  for (size_t at = 0; at < all.size(); ++at)
    counts[at % counts.size()] += static_cast<long long>(all[at]);
  return counts;
}

}  // namespace levgp
