#include "levgp/kernels/maxmin_order.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "support/random_points.h"

namespace levgp {
namespace {

Eigen::MatrixXd Uniform(int n, int d, unsigned seed) {
  return testing_support::RandomPoints(n, d, seed);
}

// A regular grid: distances tie everywhere, which the exact tie rules must survive.
Eigen::MatrixXd Grid(int side) {
  Eigen::MatrixXd x(side * side, 2);
  for (int i = 0; i < side; ++i)
    for (int j = 0; j < side; ++j) x.row(i * side + j) << i, j;
  return x;
}

double Distance2(const Eigen::MatrixXd& x, int a, int b) {
  return (x.row(a) - x.row(b)).squaredNorm();
}

TEST(MaxMinOrderTest, EachNextRowIsTheFarthestFromThoseBefore) {
  for (const Eigen::MatrixXd& x : {Uniform(400, 2, 3), Uniform(300, 3, 4), Grid(15)}) {
    const std::vector<int> order = MaxMinOrder(x);
    const int n = static_cast<int>(x.rows());
    ASSERT_EQ(static_cast<int>(order.size()), n);
    EXPECT_EQ(std::set<int>(order.begin(), order.end()).size(), static_cast<size_t>(n));
    std::vector<double> to_chosen(n, std::numeric_limits<double>::infinity());
    for (int p = 0; p < n; ++p) {
      if (p > 0) {
        double best = -1.0;
        int best_row = -1;
        // The largest distance to the chosen set among rows not yet chosen, lowest row on ties.
        std::vector<char> chosen(n, 0);
        for (int q = 0; q < p; ++q) chosen[order[q]] = 1;
        for (int i = 0; i < n; ++i) {
          if (chosen[i]) continue;
          if (to_chosen[i] > best || (to_chosen[i] == best && i < best_row)) {
            best = to_chosen[i];
            best_row = i;
          }
        }
        ASSERT_EQ(order[p], best_row) << "position " << p;
      }
      for (int i = 0; i < n; ++i) to_chosen[i] = std::min(to_chosen[i], Distance2(x, i, order[p]));
    }
  }
}

TEST(MaxMinOrderTest, RandomOrderIsASeededPermutation) {
  const Eigen::MatrixXd x = Uniform(100, 2, 5);
  const std::vector<int> a = OrderSamples(x, VecchiaOrdering::kRandom, 7);
  EXPECT_EQ(a, OrderSamples(x, VecchiaOrdering::kRandom, 7));
  EXPECT_NE(a, OrderSamples(x, VecchiaOrdering::kRandom, 8));
  std::vector<int> sorted = a;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 100; ++i) EXPECT_EQ(sorted[i], i);
  const std::vector<int> given = OrderSamples(x, VecchiaOrdering::kGiven, 7);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(given[i], i);
}

// Brute force: the `m` earlier rows nearest to position p's, ties to the earlier position.
std::vector<int> BruteNeighbours(const Eigen::MatrixXd& x, const std::vector<int>& order, int p,
                                 int m) {
  std::vector<std::pair<double, int>> all;
  for (int q = 0; q < p; ++q) all.emplace_back(Distance2(x, order[p], order[q]), q);
  std::sort(all.begin(), all.end());
  all.resize(std::min<size_t>(all.size(), m));
  std::sort(all.begin(), all.end(),
            [](const std::pair<double, int>& a, const std::pair<double, int>& b) {
              return a.second < b.second;
            });
  std::vector<int> rows;
  for (const auto& e : all) rows.push_back(order[e.second]);
  return rows;
}

TEST(NearestPreviousNeighboursTest, EqualsBruteForceUnderEveryOrdering) {
  struct Case {
    Eigen::MatrixXd x;
    VecchiaOrdering ordering;
    int m;
  };
  const std::vector<Case> cases = {{Uniform(3000, 2, 1), VecchiaOrdering::kMaxMin, 10},
                                   {Uniform(2000, 3, 2), VecchiaOrdering::kRandom, 7},
                                   {Grid(50), VecchiaOrdering::kMaxMin, 12},
                                   {Grid(40), VecchiaOrdering::kGiven, 5},
                                   {Uniform(50, 2, 9), VecchiaOrdering::kMaxMin, 200}};
  for (const Case& c : cases) {
    for (int threads : {1, 2}) {
      const NeighbourSets sets =
          NearestPreviousNeighbours(c.x, OrderSamples(c.x, c.ordering, 3), c.m, threads);
      const int n = static_cast<int>(c.x.rows());
      ASSERT_EQ(sets.num_samples(), n);
      for (int p = 0; p < n; ++p) {
        const std::vector<int> expected = BruteNeighbours(c.x, sets.order, p, c.m);
        const std::vector<int> got(sets.begin(p), sets.begin(p) + sets.size(p));
        ASSERT_EQ(got, expected) << "position " << p << " of " << n;
      }
    }
  }
}

}  // namespace
}  // namespace levgp
