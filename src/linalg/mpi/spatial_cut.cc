#include "linalg/mpi/spatial_cut.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <utility>

#include "levgp/kernels/neighbour_search.h"
#include "linalg/mpi/exchange.h"

namespace levgp {
namespace internal {
namespace {

// Keys sampled per rank for each split: the split's share is off by at most about 1 / 256 of the
// group's points.
constexpr int kSampledKeys = 256;

void SortById(int dims, RankPoints* points) {
  std::vector<int> order(points->size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [points](int a, int b) { return points->ids[a] < points->ids[b]; });
  RankPoints sorted;
  sorted.width = points->width;
  const size_t width = static_cast<size_t>(points->width);
  sorted.ids.reserve(order.size());
  sorted.coordinates.reserve(points->coordinates.size());
  sorted.values.reserve(points->values.size());
  for (int a : order) {
    sorted.ids.push_back(points->ids[a]);
    sorted.coordinates.insert(sorted.coordinates.end(),
                              points->coordinates.begin() + static_cast<size_t>(a) * dims,
                              points->coordinates.begin() + static_cast<size_t>(a + 1) * dims);
    sorted.values.insert(sorted.values.end(), points->values.begin() + a * width,
                         points->values.begin() + (a + 1) * width);
  }
  *points = std::move(sorted);
}

// Sends point t of *points to rank destination[t] of comm; *points becomes what arrives.
void MovePoints(MPI_Comm comm, int dims, const std::vector<int>& destination, RankPoints* points) {
  std::vector<int> ids = ExchangeItems(comm, destination, points->ids, 1);
  std::vector<double> coordinates = ExchangeItems(comm, destination, points->coordinates, dims);
  if (points->width > 0)
    points->values = ExchangeItems(comm, destination, points->values, points->width);
  points->ids = std::move(ids);
  points->coordinates = std::move(coordinates);
}

// The key of a split: the coordinate along the axis, then the sample id, so that keys are unique
// even on a grid.
using Key = std::pair<double, double>;

// The key below which `share` of the group's points lie, from the ranks' sampled keys.
Key SplitKey(MPI_Comm comm, const std::vector<Key>& sorted_keys, double share) {
  int size = 1;
  MPI_Comm_size(comm, &size);
  const int local = static_cast<int>(sorted_keys.size());
  const int sampled = std::min(local, kSampledKeys);
  // Each sample stands for its run of local / sampled keys and sits in that run's middle.
  std::vector<double> mine(3 * static_cast<size_t>(sampled));
  for (int s = 0; s < sampled; ++s) {
    const Key& key = sorted_keys[static_cast<size_t>((2LL * s + 1) * local / (2LL * sampled))];
    mine[3 * s] = key.first;
    mine[3 * s + 1] = key.second;
    mine[3 * s + 2] = static_cast<double>(local) / sampled;
  }
  const int width = static_cast<int>(mine.size());
  std::vector<int> counts(size);
  MPI_Allgather(&width, 1, MPI_INT, counts.data(), 1, MPI_INT, comm);
  const std::vector<int> offsets = Displacements(counts);
  std::vector<double> all(static_cast<size_t>(offsets[size - 1]) + counts[size - 1]);
  MPI_Allgatherv(mine.data(), width, MPI_DOUBLE, all.data(), counts.data(), offsets.data(),
                 MPI_DOUBLE, comm);
  const size_t samples = all.size() / 3;
  std::vector<size_t> order(samples);
  std::iota(order.begin(), order.end(), size_t{0});
  auto key = [&all](size_t s) { return Key(all[3 * s], all[3 * s + 1]); };
  std::sort(order.begin(), order.end(), [&key](size_t a, size_t b) { return key(a) < key(b); });
  double total = 0.0;
  for (size_t s = 0; s < samples; ++s) total += all[3 * s + 2];
  const double target = share * total;
  double below = 0.0;
  for (size_t s : order) {
    if (below + 0.5 * all[3 * s + 2] >= target) return key(s);
    below += all[3 * s + 2];
  }
  return Key(std::numeric_limits<double>::infinity(), 0.0);  // every point goes below
}

}  // namespace

void CutSpace(MPI_Comm comm, const Kernel& kernel, int dims, RankPoints* points) {
  MPI_Comm group;
  MPI_Comm_dup(comm, &group);
  while (true) {
    int size = 1, rank = 0;
    MPI_Comm_size(group, &size);
    MPI_Comm_rank(group, &rank);
    if (size == 1) break;
    const Eigen::MatrixXd scaled = ScaledPoints(*points, dims, kernel);
    const int local = points->size();
    // The group's bounding box (minima negated, so that one MAX reduction gives both ends).
    std::vector<double> box(2 * static_cast<size_t>(dims),
                            -std::numeric_limits<double>::infinity());
    for (int i = 0; i < local; ++i) {
      for (int c = 0; c < dims; ++c) {
        box[c] = std::max(box[c], -scaled(i, c));
        box[dims + c] = std::max(box[dims + c], scaled(i, c));
      }
    }
    MPI_Allreduce(MPI_IN_PLACE, box.data(), 2 * dims, MPI_DOUBLE, MPI_MAX, group);
    int axis = 0;
    for (int c = 1; c < dims; ++c)
      if (box[dims + c] + box[c] > box[dims + axis] + box[axis]) axis = c;
    std::vector<Key> keys(local);
    for (int i = 0; i < local; ++i) keys[i] = Key(scaled(i, axis), points->ids[i]);
    std::vector<Key> sorted_keys = keys;
    std::sort(sorted_keys.begin(), sorted_keys.end());
    // The lower half of the ranks takes the lower share of the points.
    const int lower_ranks = size / 2;
    const Key split =
        SplitKey(group, sorted_keys, static_cast<double>(lower_ranks) / static_cast<double>(size));
    // Each side's points spread evenly over its ranks, in the order of the ranks that hold them.
    long long mine[2] = {0, 0};
    for (const Key& key : keys) ++mine[key < split ? 0 : 1];
    long long before[2] = {0, 0}, total[2] = {0, 0};
    MPI_Exscan(mine, before, 2, MPI_LONG_LONG, MPI_SUM, group);
    if (rank == 0) before[0] = before[1] = 0;  // MPI_Exscan leaves rank 0's result undefined
    MPI_Allreduce(mine, total, 2, MPI_LONG_LONG, MPI_SUM, group);
    const int side_ranks[2] = {lower_ranks, size - lower_ranks};
    std::vector<int> destination(local);
    long long next[2] = {before[0], before[1]};
    for (int i = 0; i < local; ++i) {
      const int side = keys[i] < split ? 0 : 1;
      const long long index = next[side]++;
      destination[i] = (side == 0 ? 0 : lower_ranks) +
                       static_cast<int>(index * side_ranks[side] / std::max(total[side], 1LL));
    }
    MovePoints(group, dims, destination, points);
    MPI_Comm half;
    MPI_Comm_split(group, rank < lower_ranks ? 0 : 1, rank, &half);
    MPI_Comm_free(&group);
    group = half;
  }
  MPI_Comm_free(&group);
  SortById(dims, points);
}

Eigen::MatrixXd ScaledPoints(const RankPoints& points, int dims, const Kernel& kernel) {
  Eigen::MatrixXd raw(points.size(), dims);
  for (int i = 0; i < points.size(); ++i)
    for (int c = 0; c < dims; ++c)
      raw(i, c) = points.coordinates[static_cast<size_t>(i) * dims + c];
  return ScaledInputs(raw, kernel);
}

namespace {

// Collective: for each point (rows of `scaled`), the other ranks whose block's bounding box,
// widened by a little more than `radius`, holds it.
std::vector<std::vector<int>> OfferedRanks(MPI_Comm comm, const Eigen::MatrixXd& scaled,
                                           double radius) {
  int size = 1, rank = 0;
  MPI_Comm_size(comm, &size);
  MPI_Comm_rank(comm, &rank);
  const int dims = static_cast<int>(scaled.cols());
  const int points = static_cast<int>(scaled.rows());
  // A point closer than the radius to one of a rank's points lies inside that rank's box widened
  // by the radius, whatever the rounding of the box's ends.
  const double margin = radius * (1.0 + 1e-9);
  std::vector<double> box(2 * static_cast<size_t>(dims));
  for (int c = 0; c < dims; ++c) {
    box[c] = std::numeric_limits<double>::infinity();
    box[dims + c] = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < points; ++i) {
      box[c] = std::min(box[c], scaled(i, c));
      box[dims + c] = std::max(box[dims + c], scaled(i, c));
    }
    box[c] -= margin;
    box[dims + c] += margin;
  }
  std::vector<double> boxes(box.size() * static_cast<size_t>(size));
  MPI_Allgather(box.data(), 2 * dims, MPI_DOUBLE, boxes.data(), 2 * dims, MPI_DOUBLE, comm);
  std::vector<std::vector<int>> offered(points);
  for (int i = 0; i < points; ++i) {
    for (int r = 0; r < size; ++r) {
      if (r == rank) continue;
      const double* other = &boxes[2 * static_cast<size_t>(dims) * r];
      bool inside = true;
      for (int c = 0; c < dims && inside; ++c)
        inside = scaled(i, c) >= other[c] && scaled(i, c) <= other[dims + c];
      if (inside) offered[i].push_back(r);
    }
  }
  return offered;
}

}  // namespace

RankPoints FindHalo(MPI_Comm comm, const Kernel& kernel, int dims, const RankPoints& own,
                    double radius, std::vector<std::vector<int>>* offered_ranks) {
  const Eigen::MatrixXd scaled = ScaledPoints(own, dims, kernel);
  std::vector<std::vector<int>> offered_to = OfferedRanks(comm, scaled, radius);
  std::vector<int> destination;
  RankPoints offered;
  for (int i = 0; i < own.size(); ++i) {
    for (int r : offered_to[i]) {
      destination.push_back(r);
      offered.ids.push_back(own.ids[i]);
      offered.coordinates.insert(offered.coordinates.end(),
                                 own.coordinates.begin() + static_cast<size_t>(i) * dims,
                                 own.coordinates.begin() + static_cast<size_t>(i + 1) * dims);
    }
  }
  MovePoints(comm, dims, destination, &offered);
  if (offered_ranks) *offered_ranks = std::move(offered_to);
  RankPoints halo;
  if (offered.size() == 0 || own.size() == 0) return halo;
  // The searches go in chunks of candidates: at a wide radius each finds thousands of pairs, of
  // which only their existence counts.
  const RadiusSearch search(scaled);
  const Eigen::MatrixXd candidates = ScaledPoints(offered, dims, kernel);
  for (int begin = 0; begin < offered.size(); begin += kSearchChunk) {
    const int count = std::min(kSearchChunk, offered.size() - begin);
    const SparseMatrix near = search.Cross(candidates.middleRows(begin, count), radius);
    for (int c = 0; c < count; ++c) {
      if (near.outerIndexPtr()[c + 1] == near.outerIndexPtr()[c]) continue;
      const int q = begin + c;
      halo.ids.push_back(offered.ids[q]);
      halo.coordinates.insert(halo.coordinates.end(),
                              offered.coordinates.begin() + static_cast<size_t>(q) * dims,
                              offered.coordinates.begin() + static_cast<size_t>(q + 1) * dims);
    }
  }
  SortById(dims, &halo);
  return halo;
}

}  // namespace internal
}  // namespace levgp
