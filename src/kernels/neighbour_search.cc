#include "levgp/kernels/neighbour_search.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <exception>
#include <limits>
#include <memory>
#include <nanoflann.hpp>
#include <stdexcept>
#include <utility>
#include <vector>

namespace levgp {
namespace {

// Rows of an n x d Eigen matrix as nanoflann's dataset.
class PointCloudAdaptor {
 public:
  explicit PointCloudAdaptor(const Eigen::MatrixXd& points) : points_(points) {}
  size_t kdtree_get_point_count() const { return static_cast<size_t>(points_.rows()); }
  double kdtree_get_pt(size_t index, size_t dim) const {
    return points_(static_cast<Eigen::Index>(index), static_cast<Eigen::Index>(dim));
  }
  template <class BoundingBox>
  bool kdtree_get_bbox(BoundingBox& /*bbox*/) const {
    return false;
  }

 private:
  const Eigen::MatrixXd& points_;
};

using KdTree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PointCloudAdaptor>,
                                        PointCloudAdaptor, -1, int>;

// Collects the rows i >= first_row of `points` that lie strictly inside the radius of `query`. The
// tree is pruned with a slightly inflated squared radius (so no rounding in nanoflann's own
// distance drops a pair), and every candidate is re-tested with the kernel's criterion sqrt(s2) /
// radius < 1, the squared distance summed in coordinate order exactly as Kernel::ScaledDistance
// does, so that a pattern holds a pair precisely when the compact kernel can be non-zero there (a
// pair at distance exactly `radius`, where the Wendland kernel vanishes, is excluded).
class RadiusResultSet {
 public:
  RadiusResultSet(const Eigen::MatrixXd& points, const double* query, int first_row, double radius,
                  std::vector<int>* rows)
      : points_(points),
        query_(query),
        first_row_(first_row),
        radius_(radius),
        pruning_bound_(radius * radius * (1.0 + 1e-12)),
        rows_(rows) {}

  bool addPoint(double /*nanoflann_distance*/, int index) {
    if (index < first_row_) return true;
    double s2 = 0.0;
    for (Eigen::Index k = 0; k < points_.cols(); ++k) {
      const double diff = points_(index, k) - query_[k];
      s2 += diff * diff;
    }
    if (std::sqrt(s2) / radius_ < 1.0) rows_->push_back(index);
    return true;
  }
  double worstDist() const { return pruning_bound_; }
  size_t size() const { return rows_->size(); }
  bool full() const { return true; }

 private:
  const Eigen::MatrixXd& points_;
  const double* query_;
  const int first_row_;
  const double radius_;
  const double pruning_bound_;
  std::vector<int>* rows_;
};

SparseMatrix DiagonalPattern(int n) {
  SparseMatrix pattern(n, n);
  pattern.resizeNonZeros(n);
  for (int j = 0; j <= n; ++j) pattern.outerIndexPtr()[j] = j;
  for (int j = 0; j < n; ++j) {
    pattern.innerIndexPtr()[j] = j;
    pattern.valuePtr()[j] = 0.0;
  }
  return pattern;
}

}  // namespace

SparseMatrix NeighbourPattern(const Eigen::MatrixXd& points, double radius, int threads) {
  const int n = static_cast<int>(points.rows());
  const int dim = static_cast<int>(points.cols());
  // Only the diagonal when no pair can be strictly closer than the radius (or there is no space).
  if (n == 0 || dim == 0 || !(radius > 0.0)) return DiagonalPattern(n);

  const PointCloudAdaptor adaptor(points);
  const KdTree tree(dim, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(/*leaf_max_size=*/16));

  // Contiguous chunks of columns, many more than threads for load balance on clustered points; each
  // chunk's rows are kept in column order, so the inner array is their concatenation.
  const int num_threads = threads > 0 ? threads : omp_get_max_threads();
  const int num_chunks = std::max(1, std::min(n, 16 * num_threads));
  std::vector<std::vector<int>> chunk_rows(num_chunks);
  std::vector<int> column_count(n, 0);
  std::exception_ptr failure;
  std::atomic<bool> failed(false);

#pragma omp parallel for schedule(dynamic, 1) num_threads(num_threads)
  for (int chunk = 0; chunk < num_chunks; ++chunk) {
    // Nothing thrown in here may leave the parallel region: record the first failure and stop.
    if (failed.load()) continue;
    try {
      const int begin = static_cast<int>(static_cast<long long>(chunk) * n / num_chunks);
      const int end = static_cast<int>(static_cast<long long>(chunk + 1) * n / num_chunks);
      std::vector<int>& rows = chunk_rows[chunk];
      std::vector<double> query(dim);
      const nanoflann::SearchParams params(/*checks_IGNORED_=*/32, /*eps_=*/0.0f,
                                           /*sorted_=*/false);
      for (int j = begin; j < end; ++j) {
        for (int k = 0; k < dim; ++k) query[k] = points(j, k);
        const size_t first = rows.size();
        RadiusResultSet result(points, query.data(), j, radius, &rows);
        tree.findNeighbors(result, query.data(), params);
        std::sort(rows.begin() + static_cast<std::ptrdiff_t>(first), rows.end());
        column_count[j] = static_cast<int>(rows.size() - first);
      }
    } catch (...) {
#pragma omp critical(levgp_neighbour_search_failure)
      {
        if (!failed.exchange(true)) failure = std::current_exception();
      }
    }
  }
  if (failure) std::rethrow_exception(failure);

  SparseMatrix pattern(n, n);
  long long nnz = 0;
  for (int j = 0; j < n; ++j) nnz += column_count[j];
  if (nnz > std::numeric_limits<int>::max()) {
    throw std::length_error("NeighbourPattern: more non-zeros than an int index can hold");
  }
  pattern.resizeNonZeros(static_cast<Eigen::Index>(nnz));
  int* outer = pattern.outerIndexPtr();
  outer[0] = 0;
  for (int j = 0; j < n; ++j) outer[j + 1] = outer[j] + column_count[j];
  int* inner = pattern.innerIndexPtr();
  for (const std::vector<int>& rows : chunk_rows)
    inner = std::copy(rows.begin(), rows.end(), inner);
  std::fill(pattern.valuePtr(), pattern.valuePtr() + nnz, 0.0);
  return pattern;
}

struct RadiusSearch::Tree {
  explicit Tree(const Eigen::MatrixXd& rows)
      : points(rows),
        adaptor(points),
        index(static_cast<int>(std::max<Eigen::Index>(1, points.cols())), adaptor,
              nanoflann::KDTreeSingleIndexAdaptorParams(/*leaf_max_size=*/16)) {}
  const Eigen::MatrixXd points;
  const PointCloudAdaptor adaptor;  // refers to `points`, so the tree is never copied or moved
  const KdTree index;
};

RadiusSearch::RadiusSearch(const Eigen::MatrixXd& points) : tree_(std::make_unique<Tree>(points)) {}
RadiusSearch::~RadiusSearch() = default;
RadiusSearch::RadiusSearch(RadiusSearch&&) noexcept = default;
RadiusSearch& RadiusSearch::operator=(RadiusSearch&&) noexcept = default;

SparseMatrix RadiusSearch::Cross(const Eigen::MatrixXd& queries, double radius, int threads) const {
  const Eigen::MatrixXd& points = tree_->points;
  const int n = static_cast<int>(points.rows());
  const int q = static_cast<int>(queries.rows());
  const int dim = static_cast<int>(points.cols());
  if (q > 0 && queries.cols() != dim)
    throw std::invalid_argument("RadiusSearch::Cross: queries have the wrong number of columns");
  SparseMatrix pattern(n, q);
  if (n == 0 || q == 0 || dim == 0 || !(radius > 0.0)) {
    pattern.makeCompressed();
    return pattern;
  }
  const int num_threads = threads > 0 ? threads : omp_get_max_threads();
  std::vector<std::vector<int>> rows_of(q);
#pragma omp parallel for schedule(dynamic, 64) num_threads(num_threads)
  for (int c = 0; c < q; ++c) {
    std::vector<double> query(dim);
    for (int k = 0; k < dim; ++k) query[k] = queries(c, k);
    const nanoflann::SearchParams params(32, 0.0f, false);
    RadiusResultSet result(points, query.data(), 0, radius, &rows_of[c]);
    tree_->index.findNeighbors(result, query.data(), params);
    std::sort(rows_of[c].begin(), rows_of[c].end());
  }
  long long nnz = 0;
  for (const std::vector<int>& rows : rows_of) nnz += static_cast<long long>(rows.size());
  if (nnz > std::numeric_limits<int>::max())
    throw std::length_error("CrossNeighbourPattern: more non-zeros than an int index can hold");
  pattern.resizeNonZeros(static_cast<Eigen::Index>(nnz));
  int* outer = pattern.outerIndexPtr();
  int* inner = pattern.innerIndexPtr();
  outer[0] = 0;
  for (int c = 0; c < q; ++c) {
    outer[c + 1] = outer[c] + static_cast<int>(rows_of[c].size());
    std::copy(rows_of[c].begin(), rows_of[c].end(), inner + outer[c]);
  }
  std::fill(pattern.valuePtr(), pattern.valuePtr() + nnz, 0.0);
  return pattern;
}

SparseMatrix CrossNeighbourPattern(const Eigen::MatrixXd& points, const Eigen::MatrixXd& queries,
                                   double radius, int threads) {
  if (points.rows() == 0 || queries.rows() == 0 || points.cols() == 0 || !(radius > 0.0)) {
    SparseMatrix pattern(points.rows(), queries.rows());
    pattern.makeCompressed();
    return pattern;
  }
  return RadiusSearch(points).Cross(queries, radius, threads);
}

Eigen::MatrixXi RadiusSearch::Nearest(int begin, int count, int k, int threads) const {
  const Eigen::MatrixXd& points = tree_->points;
  const int n = static_cast<int>(points.rows());
  if (begin < 0 || count < 0 || begin + count > n)
    throw std::invalid_argument("RadiusSearch::Nearest: rows outside the tree's points");
  const int wanted = std::max(0, std::min(k, n - 1));
  Eigen::MatrixXi nearest(count, wanted);
  if (wanted == 0 || count == 0) return nearest;
  if (points.cols() == 0) {
    // Every distance is 0: the lowest other indices, as the ties below are broken.
    for (int r = 0; r < count; ++r)
      for (int p = 0, j = 0; p < wanted; ++j)
        if (j != begin + r) nearest(r, p++) = j;
    return nearest;
  }
  const int num_threads = threads > 0 ? threads : omp_get_max_threads();
#pragma omp parallel num_threads(num_threads)
  {
    std::vector<int> index(static_cast<size_t>(wanted) + 1);
    std::vector<double> distance(static_cast<size_t>(wanted) + 1);
    std::vector<std::pair<double, int>> found;
    std::vector<double> query(static_cast<size_t>(points.cols()));
#pragma omp for schedule(dynamic, 256)
    for (int r = 0; r < count; ++r) {
      const int i = begin + r;
      for (Eigen::Index c = 0; c < points.cols(); ++c) query[static_cast<size_t>(c)] = points(i, c);
      const size_t hits = tree_->index.knnSearch(query.data(), static_cast<size_t>(wanted) + 1,
                                                 index.data(), distance.data());
      // wanted + 1 hits (wanted <= n - 1): the point itself among them unless duplicates crowd it
      // out, so at least wanted others either way.
      found.clear();
      for (size_t h = 0; h < hits; ++h)
        if (index[h] != i) found.emplace_back(distance[h], index[h]);
      std::sort(found.begin(), found.end());
      for (int p = 0; p < wanted; ++p) nearest(r, p) = found[static_cast<size_t>(p)].second;
    }
  }
  return nearest;
}

Eigen::MatrixXi RadiusSearch::NearestTo(const Eigen::MatrixXd& queries, int k, int threads) const {
  const Eigen::MatrixXd& points = tree_->points;
  const int n = static_cast<int>(points.rows());
  const int q = static_cast<int>(queries.rows());
  if (q > 0 && queries.cols() != points.cols())
    throw std::invalid_argument(
        "RadiusSearch::NearestTo: queries have the wrong number of columns");
  const int wanted = std::max(0, std::min(k, n));
  Eigen::MatrixXi nearest(q, wanted);
  if (wanted == 0 || q == 0) return nearest;
  if (points.cols() == 0) {
    for (int r = 0; r < q; ++r)
      for (int p = 0; p < wanted; ++p) nearest(r, p) = p;
    return nearest;
  }
  const int num_threads = threads > 0 ? threads : omp_get_max_threads();
#pragma omp parallel num_threads(num_threads)
  {
    std::vector<int> index(static_cast<size_t>(wanted));
    std::vector<double> distance(static_cast<size_t>(wanted));
    std::vector<std::pair<double, int>> found;
    std::vector<double> query(static_cast<size_t>(points.cols()));
#pragma omp for schedule(dynamic, 256)
    for (int r = 0; r < q; ++r) {
      for (Eigen::Index c = 0; c < points.cols(); ++c)
        query[static_cast<size_t>(c)] = queries(r, c);
      const size_t hits = tree_->index.knnSearch(query.data(), static_cast<size_t>(wanted),
                                                 index.data(), distance.data());
      found.clear();
      for (size_t h = 0; h < hits; ++h) found.emplace_back(distance[h], index[h]);
      std::sort(found.begin(), found.end());
      for (int p = 0; p < wanted; ++p) nearest(r, p) = found[static_cast<size_t>(p)].second;
    }
  }
  return nearest;
}

int RadiusSearch::rows() const { return static_cast<int>(tree_->points.rows()); }

Eigen::MatrixXi NearestNeighbours(const Eigen::MatrixXd& points, int k, int threads) {
  const int n = static_cast<int>(points.rows());
  return RadiusSearch(points).Nearest(0, n, k, threads);
}

std::vector<int> SpatialOrder(const Eigen::MatrixXd& points, int leaf) {
  const int n = static_cast<int>(points.rows());
  std::vector<int> order(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) order[static_cast<size_t>(i)] = i;
  if (points.cols() == 0) return order;
  leaf = std::max(1, leaf);
  std::vector<std::pair<int, int>> ranges = {{0, n}};
  while (!ranges.empty()) {
    const auto [begin, end] = ranges.back();
    ranges.pop_back();
    if (end - begin <= leaf) continue;
    Eigen::Index widest = 0;
    double widest_extent = -1.0;
    for (Eigen::Index k = 0; k < points.cols(); ++k) {
      double low = std::numeric_limits<double>::infinity(), high = -low;
      for (int r = begin; r < end; ++r) {
        low = std::min(low, points(order[static_cast<size_t>(r)], k));
        high = std::max(high, points(order[static_cast<size_t>(r)], k));
      }
      if (high - low > widest_extent) {
        widest_extent = high - low;
        widest = k;
      }
    }
    const int middle = begin + (end - begin) / 2;
    std::nth_element(order.begin() + begin, order.begin() + middle, order.begin() + end,
                     [&points, widest](int a, int b) {
                       const double pa = points(a, widest), pb = points(b, widest);
                       return pa < pb || (pa == pb && a < b);
                     });
    ranges.emplace_back(begin, middle);
    ranges.emplace_back(middle, end);
  }
  return order;
}

}  // namespace levgp
