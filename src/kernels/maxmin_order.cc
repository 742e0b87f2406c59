#include "levgp/kernels/maxmin_order.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <nanoflann.hpp>
#include <random>
#include <utility>

#include "kernels/enum_names.h"
#include "kernels/parallel.h"

namespace levgp {
namespace {

// The first `count` points of a matrix as nanoflann's dataset (a prefix of the ordering): rows of
// an n x d matrix, or with `transposed` columns of a d x n one.
class PrefixAdaptor {
 public:
  PrefixAdaptor(const Eigen::MatrixXd& points, size_t count, bool transposed = false)
      : points_(points), count_(count), transposed_(transposed) {}
  size_t kdtree_get_point_count() const { return count_; }
  double kdtree_get_pt(size_t index, size_t dim) const {
    const auto i = static_cast<Eigen::Index>(index), k = static_cast<Eigen::Index>(dim);
    return transposed_ ? points_(k, i) : points_(i, k);
  }
  template <class BoundingBox>
  bool kdtree_get_bbox(BoundingBox& /*bbox*/) const {
    return false;
  }

 private:
  const Eigen::MatrixXd& points_;
  size_t count_;
  bool transposed_;
};

using PrefixTree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PrefixAdaptor>,
                                        PrefixAdaptor, -1, int>;

double SquaredDistance(const Eigen::MatrixXd& points, Eigen::Index a, Eigen::Index b) {
  double s2 = 0.0;
  for (Eigen::Index k = 0; k < points.cols(); ++k) {
    const double diff = points(a, k) - points(b, k);
    s2 += diff * diff;
  }
  return s2;
}

// A binary max-heap of rows keyed by their squared distance to the chosen set, whose keys only
// ever fall (a new chosen row can only come closer): one slot per row, no stale entries.
class DistanceHeap {
 public:
  explicit DistanceHeap(const std::vector<double>& key) : key_(key), slot_(key.size()) {
    heap_.resize(key.size());
    for (size_t i = 0; i < key.size(); ++i) heap_[i] = static_cast<int>(i);
    for (size_t i = 0; i < heap_.size(); ++i) slot_[heap_[i]] = static_cast<int>(i);
    for (int i = static_cast<int>(heap_.size()) / 2 - 1; i >= 0; --i) Down(i);
  }
  bool empty() const { return heap_.empty(); }
  int Pop() {
    const int top = heap_[0];
    Move(static_cast<int>(heap_.size()) - 1, 0);
    heap_.pop_back();
    slot_[top] = -1;
    if (!heap_.empty()) Down(0);
    return top;
  }
  /// After key[row] fell.
  void Decreased(int row) { Down(slot_[row]); }

 private:
  // Larger key first; ties to the lower row, so that the ordering does not depend on the heap.
  bool Before(int a, int b) const { return key_[a] > key_[b] || (key_[a] == key_[b] && a < b); }
  void Move(int from, int to) {
    heap_[to] = heap_[from];
    slot_[heap_[to]] = to;
  }
  void Down(int i) {
    const int n = static_cast<int>(heap_.size());
    const int row = heap_[i];
    while (true) {
      int child = 2 * i + 1;
      if (child >= n) break;
      if (child + 1 < n && Before(heap_[child + 1], heap_[child])) ++child;
      if (!Before(heap_[child], row)) break;
      Move(child, i);
      i = child;
    }
    heap_[i] = row;
    slot_[row] = i;
  }

  const std::vector<double>& key_;
  std::vector<int> heap_;
  std::vector<int> slot_;
};

// The rows within a squared radius, for findNeighbors (nanoflann 1.4's result-set interface).
class BallCollector {
 public:
  void Reset(double radius2) {
    radius2_ = radius2;
    rows.clear();
  }
  bool addPoint(double distance2, int index) {
    if (distance2 < radius2_) rows.push_back(index);
    return true;
  }
  double worstDist() const { return radius2_; }
  size_t size() const { return rows.size(); }
  bool full() const { return true; }
  std::vector<int> rows;

 private:
  double radius2_ = 0.0;
};

constexpr internal::EnumName<VecchiaOrdering> kVecchiaOrderingNames[] = {
    {VecchiaOrdering::kMaxMin, "maxmin"},
    {VecchiaOrdering::kRandom, "random"},
    {VecchiaOrdering::kGiven, "given"},
};
}  // namespace

const char* ToString(VecchiaOrdering ordering) {
  return internal::NameOf(kVecchiaOrderingNames, ordering);
}

bool FromString(const std::string& text, VecchiaOrdering* ordering) {
  return internal::ValueOf(kVecchiaOrderingNames, text, ordering);
}

std::vector<int> MaxMinOrder(const Eigen::MatrixXd& points) {
  const int n = static_cast<int>(points.rows());
  std::vector<int> order;
  if (n == 0) return order;
  order.reserve(n);
  const Eigen::RowVectorXd centre = points.colwise().mean();
  int first = 0;
  double nearest = std::numeric_limits<double>::infinity();
  for (int i = 0; i < n; ++i) {
    const double s2 = (points.row(i) - centre).squaredNorm();
    if (s2 < nearest) {
      nearest = s2;
      first = i;
    }
  }
  std::vector<double> key(n);
  for (int i = 0; i < n; ++i) key[i] = SquaredDistance(points, i, first);
  key[first] = std::numeric_limits<double>::infinity();
  DistanceHeap heap(key);
  heap.Pop();  // the first row, on top with its infinite key
  key[first] = 0.0;
  order.push_back(first);
  std::vector<char> chosen(n, 0);
  chosen[first] = 1;
  const PrefixAdaptor adaptor(points, static_cast<size_t>(n));
  PrefixTree tree(static_cast<int>(points.cols()), adaptor,
                  nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tree.buildIndex();
  BallCollector ball;
  std::vector<double> query(static_cast<size_t>(points.cols()));
  const nanoflann::SearchParams search(32, 0.0f, false);
  while (!heap.empty()) {
    const int row = heap.Pop();
    chosen[row] = 1;
    order.push_back(row);
    const double radius2 = key[row];
    key[row] = 0.0;
    if (!(radius2 > 0.0)) continue;  // a duplicate of a chosen row moves nothing closer
    // Every row this one moves closer lies strictly within its own distance to the chosen set
    // (each key is at most the largest, which this row's is); the bound is widened a little so
    // that nanoflann's rounding drops none of them.
    ball.Reset(radius2 * (1.0 + 1e-12));
    for (Eigen::Index k = 0; k < points.cols(); ++k) query[static_cast<size_t>(k)] = points(row, k);
    tree.findNeighbors(ball, query.data(), search);
    for (const int other : ball.rows) {
      if (chosen[other]) continue;
      const double s2 = SquaredDistance(points, other, row);
      if (s2 < key[other]) {
        key[other] = s2;
        heap.Decreased(other);
      }
    }
  }
  return order;
}

std::vector<int> OrderSamples(const Eigen::MatrixXd& points, VecchiaOrdering ordering,
                              std::uint64_t seed) {
  const int n = static_cast<int>(points.rows());
  if (ordering == VecchiaOrdering::kMaxMin) return MaxMinOrder(points);
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  if (ordering == VecchiaOrdering::kRandom) {
    // Fisher-Yates with mt19937_64, whose stream the standard fixes (std::shuffle's is not).
    std::mt19937_64 engine(seed);
    for (int i = n - 1; i > 0; --i) {
      const int j = static_cast<int>(engine() % static_cast<std::uint64_t>(i + 1));
      std::swap(order[i], order[j]);
    }
  }
  return order;
}

NeighbourSets NearestPreviousNeighbours(const Eigen::MatrixXd& points, std::vector<int> order,
                                        int neighbours, int threads) {
  const int n = static_cast<int>(order.size());
  const int d = static_cast<int>(points.cols());
  NeighbourSets sets;
  sets.order = std::move(order);
  sets.offsets.assign(n + 1, 0);
  const int m = std::max(0, neighbours);
  for (int p = 0; p < n; ++p) sets.offsets[p + 1] = sets.offsets[p] + std::min(p, m);
  sets.members.resize(static_cast<size_t>(sets.offsets[n]));
  if (n == 0 || m == 0) return sets;
  // The points in the ordering's order, so that every prefix of the ordering is a prefix of rows.
  // d x n: each point's coordinates contiguous, as nanoflann's queries read them.
  Eigen::MatrixXd ordered(d, n);
  for (int p = 0; p < n; ++p) ordered.col(p) = points.row(sets.order[p]).transpose();
  // Trees over the prefixes [0, 2^j) of the ordering (and the whole): position p asks the
  // smallest one that holds it, where at least half the rows come before it.
  std::vector<std::unique_ptr<PrefixAdaptor>> adaptors;
  std::vector<std::unique_ptr<PrefixTree>> trees;
  std::vector<int> tree_size;
  const int brute_below = std::max(4 * m, 64);
  for (long long size = brute_below;; size *= 2) {
    const int count = static_cast<int>(std::min<long long>(size, n));
    adaptors.push_back(
        std::make_unique<PrefixAdaptor>(ordered, static_cast<size_t>(count), /*transposed=*/true));
    trees.push_back(std::make_unique<PrefixTree>(d, *adaptors.back(),
                                                 nanoflann::KDTreeSingleIndexAdaptorParams(16)));
    trees.back()->buildIndex();
    tree_size.push_back(count);
    if (count == n) break;
  }
  const int team = internal::ThreadCount(threads, static_cast<double>(n) * m * 20.0);
#pragma omp parallel num_threads(team)
  {
    std::vector<std::pair<double, int>> found;
    std::vector<int> indices;
    std::vector<double> distances;
#pragma omp for schedule(dynamic, 256)
    for (int p = 1; p < n; ++p) {
      const int want = std::min(p, m);
      found.clear();
      const double* query = ordered.col(p).data();
      auto consider = [&](int q) {
        double s2 = 0.0;
        for (int k = 0; k < d; ++k) {
          const double diff = ordered(k, q) - query[k];
          s2 += diff * diff;
        }
        found.emplace_back(s2, q);
      };
      if (p < brute_below || want == p) {
        for (int q = 0; q < p; ++q) consider(q);
      } else {
        int t = 0;
        while (tree_size[t] <= p) ++t;
        const int size = tree_size[t];
        // Positions before p make up p / size of this prefix, near p as everywhere: ask for
        // enough candidates that about 1.5 want of them come before it.
        int k = std::min(size, static_cast<int>(std::ceil(1.5 * want * size / p)) + 2);
        while (true) {
          indices.resize(k);
          distances.resize(k);
          const size_t got =
              trees[t]->knnSearch(query, static_cast<size_t>(k), indices.data(), distances.data());
          found.clear();
          for (size_t e = 0; e < got; ++e)
            if (indices[e] < p) consider(indices[e]);
          if (k >= size) break;
          // Rows not returned lie at least as far as the k-th candidate: the nearest `want` are
          // exact once the want-th lies strictly closer (a tie, frequent on grids, could hide an
          // earlier row at the same distance).
          if (static_cast<int>(found.size()) >= want) {
            std::nth_element(found.begin(), found.begin() + (want - 1), found.end());
            if (found[want - 1].first < distances[got - 1]) break;
          }
          k = std::min(size, 2 * k);
        }
      }
      std::partial_sort(found.begin(), found.begin() + want, found.end());
      int* out = sets.members.data() + sets.offsets[p];
      std::sort(found.begin(), found.begin() + want,
                [](const std::pair<double, int>& a, const std::pair<double, int>& b) {
                  return a.second < b.second;
                });
      for (int e = 0; e < want; ++e) out[e] = sets.order[found[e].second];
    }
  }
  return sets;
}

}  // namespace levgp
