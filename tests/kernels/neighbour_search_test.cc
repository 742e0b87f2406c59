#include "levgp/kernels/neighbour_search.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>
#include <utility>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/neighbor_search.h"  // the deprecated spelling still compiles
#include "support/random_points.h"

namespace levgp {
namespace {

using Pair = std::pair<int, int>;  // (row, column), row >= column

using testing_support::RandomPoints;

// All pairs i >= j with ||x_i - x_j|| < radius, by brute force.
std::set<Pair> BruteForcePairs(const Eigen::MatrixXd& points, double radius) {
  std::set<Pair> pairs;
  for (int j = 0; j < points.rows(); ++j) {
    for (int i = j; i < points.rows(); ++i) {
      if (i == j || (points.row(i) - points.row(j)).norm() < radius) pairs.insert({i, j});
    }
  }
  return pairs;
}

// Checks the structural contract (compressed, lower, sorted, zero values) and returns the pairs.
std::set<Pair> PatternPairs(const SparseMatrix& pattern) {
  EXPECT_TRUE(pattern.isCompressed());
  EXPECT_EQ(pattern.rows(), pattern.cols());
  std::set<Pair> pairs;
  for (int j = 0; j < pattern.outerSize(); ++j) {
    int previous = -1;
    for (SparseMatrix::InnerIterator it(pattern, j); it; ++it) {
      EXPECT_GE(it.row(), j);
      EXPECT_GT(it.row(), previous) << "rows not strictly increasing in column " << j;
      EXPECT_EQ(it.value(), 0.0);
      previous = static_cast<int>(it.row());
      pairs.insert({static_cast<int>(it.row()), j});
    }
  }
  EXPECT_EQ(static_cast<long long>(pairs.size()), static_cast<long long>(pattern.nonZeros()));
  return pairs;
}

struct NeighbourCase {
  int n;
  int dim;
  double radius;
  int duplicates;  // Rows copied over earlier rows.
  int threads;
};

class NeighbourPatternTest : public ::testing::TestWithParam<NeighbourCase> {};

TEST_P(NeighbourPatternTest, EqualsBruteForce) {
  const NeighbourCase& c = GetParam();
  Eigen::MatrixXd points = RandomPoints(c.n, c.dim, 17u + c.n + c.dim);
  for (int k = 0; k < c.duplicates; ++k) points.row(c.n - 1 - 3 * k) = points.row(2 * k);
  const SparseMatrix pattern = NeighbourPattern(points, c.radius, c.threads);
  const std::set<Pair> expected = BruteForcePairs(points, c.radius);
  EXPECT_EQ(PatternPairs(pattern), expected);
  if (c.duplicates > 0) {
    EXPECT_TRUE(expected.count({c.n - 1, 0})) << "duplicates must be neighbours";
  }
}

INSTANTIATE_TEST_SUITE_P(Clouds, NeighbourPatternTest,
                         ::testing::Values(NeighbourCase{300, 2, 0.08, 0, 1},  // ~6 neighbours
                                           NeighbourCase{300, 2, 0.08, 0, 2},  // same, two threads
                                           NeighbourCase{400, 2, 0.15, 10,
                                                         0},  // duplicates, default threads
                                           NeighbourCase{250, 3, 0.2, 5, 2},   // 3-D
                                           NeighbourCase{200, 1, 0.01, 3, 2},  // 1-D
                                           NeighbourCase{150, 5, 0.6, 0, 2},   // 5-D
                                           NeighbourCase{120, 2, 1e-9, 0, 2},  // only the diagonal
                                           NeighbourCase{90, 2, 2.0, 4, 2},    // all pairs
                                           NeighbourCase{1, 2, 0.5, 0, 1}));

TEST(NeighbourPatternTest, TinyRadiusKeepsOnlyTheDiagonal) {
  const SparseMatrix pattern = NeighbourPattern(RandomPoints(100, 2, 3u), 1e-9, 2);
  EXPECT_EQ(pattern.nonZeros(), 100);
  for (int j = 0; j < 100; ++j) EXPECT_EQ(pattern.coeff(j, j), 0.0);
}

TEST(NeighbourPatternTest, HugeRadiusKeepsAllPairs) {
  const int n = 70;
  const SparseMatrix pattern = NeighbourPattern(RandomPoints(n, 3, 4u), 10.0, 2);
  EXPECT_EQ(pattern.nonZeros(), n * (n + 1) / 2);
}

// A 4 x 4 grid of spacing 1/4 (exact in binary): pairs at distance exactly the radius are out,
// because the Wendland kernel is zero there.
TEST(NeighbourPatternTest, PairsAtExactlyTheRadiusAreExcluded) {
  Eigen::MatrixXd grid(16, 2);
  for (int i = 0; i < 16; ++i) grid.row(i) << 0.25 * (i % 4), 0.25 * (i / 4);
  EXPECT_EQ(NeighbourPattern(grid, 0.25, 1).nonZeros(), 16);
  // Just above: the 24 horizontal and vertical neighbours join.
  EXPECT_EQ(NeighbourPattern(grid, 0.25 * (1.0 + 1e-12), 1).nonZeros(), 16 + 24);
  const Kernel wendland = Kernel::Wendland(1.0, 0.25, 0.0);
  const double origin[2] = {0.0, 0.0};
  const double right[2] = {0.25, 0.0};
  EXPECT_EQ(wendland.Evaluate(origin, right, 2), 0.0);
}

TEST(NeighbourPatternTest, EmptyAndDegenerateInputs) {
  EXPECT_EQ(NeighbourPattern(Eigen::MatrixXd(0, 2), 1.0).rows(), 0);
  EXPECT_EQ(NeighbourPattern(RandomPoints(10, 2, 5u), 0.0).nonZeros(), 10);
  EXPECT_EQ(NeighbourPattern(RandomPoints(10, 2, 5u), -1.0).nonZeros(), 10);
  // Ten copies of one point: all pairs, whatever the (positive) radius.
  const Eigen::MatrixXd same = Eigen::MatrixXd::Constant(10, 2, 0.3);
  EXPECT_EQ(NeighbourPattern(same, 1e-12).nonZeros(), 55);
}

// The old spelling (one release of grace, docs/api.md) gives the same patterns.
TEST(NeighbourPatternTest, TheDeprecatedSpellingGivesTheSamePatterns) {
  const Eigen::MatrixXd points = RandomPoints(300, 2, 7);
  const Eigen::MatrixXd queries = RandomPoints(40, 2, 8);
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
  const SparseMatrix old = NeighborPattern(points, 0.1);
  const SparseMatrix old_cross = CrossNeighborPattern(points, queries, 0.1);
#pragma GCC diagnostic pop
  const SparseMatrix now = NeighbourPattern(points, 0.1);
  const SparseMatrix cross = CrossNeighbourPattern(points, queries, 0.1);
  ASSERT_GT(now.nonZeros(), 300);
  ASSERT_GT(cross.nonZeros(), 0);
  EXPECT_TRUE(old.isApprox(now));
  EXPECT_EQ(old.nonZeros(), now.nonZeros());
  EXPECT_EQ(old_cross.nonZeros(), cross.nonZeros());
  EXPECT_TRUE(old_cross.isApprox(cross));
}

TEST(RadiusSearchTest, CrossEqualsBruteForceOverManyBatches) {
  const Eigen::MatrixXd points = RandomPoints(400, 2, 11u);
  const double radius = 0.08;
  const RadiusSearch search(points);
  for (int batch = 0; batch < 3; ++batch) {
    const Eigen::MatrixXd queries = RandomPoints(60, 2, 20u + batch);
    const SparseMatrix cross = search.Cross(queries, radius, 2);
    ASSERT_EQ(cross.rows(), 400);
    ASSERT_EQ(cross.cols(), 60);
    std::set<Pair> expected, found;
    for (int c = 0; c < queries.rows(); ++c)
      for (int i = 0; i < points.rows(); ++i)
        if ((points.row(i) - queries.row(c)).norm() < radius) expected.insert({i, c});
    for (int c = 0; c < cross.outerSize(); ++c) {
      int previous = -1;
      for (SparseMatrix::InnerIterator it(cross, c); it; ++it) {
        EXPECT_GT(it.row(), previous);
        previous = static_cast<int>(it.row());
        found.insert({static_cast<int>(it.row()), c});
      }
    }
    EXPECT_FALSE(expected.empty());
    EXPECT_EQ(found, expected) << "batch " << batch;
    const SparseMatrix once = CrossNeighbourPattern(points, queries, radius, 1);
    EXPECT_TRUE(once.isApprox(cross) && once.nonZeros() == cross.nonZeros());
  }
}

TEST(SpatialOrderTest, APermutationThatKeepsNeighboursTogether) {
  // In one dimension and leaves of one row, the order is the sorted order.
  Eigen::MatrixXd line(7, 1);
  line << 0.5, 0.1, 0.9, 0.3, 0.7, 0.2, 0.6;
  const std::vector<int> sorted = SpatialOrder(line, 1);
  for (size_t r = 1; r < sorted.size(); ++r) EXPECT_LT(line(sorted[r - 1], 0), line(sorted[r], 0));
  // In the plane: every row once, and consecutive rows far closer than in the input's order.
  const Eigen::MatrixXd points = RandomPoints(4000, 2, 3u);
  const std::vector<int> order = SpatialOrder(points, 16);
  ASSERT_EQ(order.size(), 4000u);
  EXPECT_EQ(std::set<int>(order.begin(), order.end()).size(), 4000u);
  double ordered = 0.0, given = 0.0;
  for (int r = 1; r < 4000; ++r) {
    ordered += (points.row(order[r]) - points.row(order[r - 1])).norm();
    given += (points.row(r) - points.row(r - 1)).norm();
  }
  EXPECT_LT(ordered, 0.1 * given);
  EXPECT_EQ(SpatialOrder(Eigen::MatrixXd(0, 2)).size(), 0u);
}

// The k nearest a block of rows at a time are the rows of the whole table, which is brute force:
// the nearest other points by distance, ties to the lower index (duplicated points make ties).
TEST(RadiusSearchTest, NearestInBlocksEqualsTheWholeTableAndBruteForce) {
  Eigen::MatrixXd points = testing_support::RandomPoints(700, 2, 81u);
  points.row(5) = points.row(6);  // a tie
  const int k = 9;
  const Eigen::MatrixXi table = NearestNeighbours(points, k, 2);
  const RadiusSearch search(points);
  ASSERT_EQ(search.rows(), 700);
  for (int begin : {0, 3, 650}) {
    const int count = std::min(50, 700 - begin);
    const Eigen::MatrixXi block = search.Nearest(begin, count, k, 2);
    ASSERT_EQ(block.rows(), count);
    EXPECT_EQ(block, table.middleRows(begin, count));
  }
  for (int i : {0, 5, 6, 333}) {
    std::vector<std::pair<double, int>> all;
    for (int j = 0; j < 700; ++j)
      if (j != i) all.emplace_back((points.row(j) - points.row(i)).squaredNorm(), j);
    std::sort(all.begin(), all.end());
    for (int p = 0; p < k; ++p) EXPECT_EQ(table(i, p), all[p].second) << i << " " << p;
  }
  EXPECT_THROW(search.Nearest(690, 20, k), std::invalid_argument);
}

}  // namespace
}  // namespace levgp
