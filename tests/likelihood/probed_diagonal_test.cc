#include "levgp/likelihood/probed_diagonal.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "support/random_points.h"

namespace levgp {
namespace {

using testing_support::RandomPoints;

TEST(ColourByDistance, NoTwoCloseRowsShareAColour) {
  const Eigen::MatrixXd x = RandomPoints(3000, 2, 3);
  const double distance = 0.06;
  const DistanceColouring colouring = ColourByDistance(x, distance, 2);
  ASSERT_EQ(colouring.colour.size(), 3000u);
  int largest_ball = 0;
  for (int i = 0; i < 3000; ++i) {
    ASSERT_GE(colouring.colour[i], 0);
    ASSERT_LT(colouring.colour[i], colouring.colours);
    int ball = 0;
    for (int j = 0; j < 3000; ++j) {
      if ((x.row(i) - x.row(j)).norm() >= distance) continue;
      ++ball;
      if (j != i) {
        ASSERT_NE(colouring.colour[i], colouring.colour[j]) << i << " " << j;
      }
    }
    largest_ball = std::max(largest_ball, ball);
  }
  // Greedy never needs more colours than the largest ball holds rows.
  EXPECT_LE(colouring.colours, largest_ball);
  EXPECT_GE(colouring.colours, 3000 * M_PI * distance * distance / 2);
}

// The rows are coloured in the Z-order of their coordinates, not in the file's order: a shuffled
// file gets the same colour per point, and a spatially coherent order needs fewer colours than
// the file's random one (greedy in index order needed 153 where Z-order needs 135 on 10^5 points).
TEST(ColourByDistance, ColoursFollowThePointsNotTheRowOrder) {
  const Eigen::MatrixXd x = RandomPoints(4000, 2, 8);
  const double distance = 0.08;
  const DistanceColouring colouring = ColourByDistance(x, distance, 2);
  std::vector<int> shuffle(4000);
  for (int i = 0; i < 4000; ++i) shuffle[i] = (i * 1237) % 4000;  // 1237 is prime to 4000
  Eigen::MatrixXd shuffled(4000, 2);
  for (int i = 0; i < 4000; ++i) shuffled.row(i) = x.row(shuffle[i]);
  const DistanceColouring again = ColourByDistance(shuffled, distance, 1);
  ASSERT_EQ(again.colours, colouring.colours);
  for (int i = 0; i < 4000; ++i) ASSERT_EQ(again.colour[i], colouring.colour[shuffle[i]]) << i;
  // Greedy in the rows' own (random) order, written out here as the reference.
  std::vector<int> colour(4000, -1);
  int colours = 0;
  for (int i = 0; i < 4000; ++i) {
    std::vector<bool> taken(colours, false);
    for (int j = 0; j < i; ++j)
      if ((x.row(i) - x.row(j)).norm() < distance) taken[colour[j]] = true;
    int c = 0;
    while (c < colours && taken[c]) ++c;
    if (c == colours) ++colours;
    colour[i] = c;
  }
  EXPECT_LT(colouring.colours, colours);
}

// A Wendland K of 2,000 samples (about 40 neighbours), factorised by CHOLMOD, whose exact
// diag(K^-1) is the reference.
class ProbedDiagonalTest : public ::testing::Test {
 protected:
  void SetUp() override {
    x_ = RandomPoints(2000, 2, 5);
    Eigen::MatrixXd y(2000, 1);
    for (int i = 0; i < 2000; ++i) y(i, 0) = std::sin(6.0 * x_(i, 0)) * std::cos(4.0 * x_(i, 1));
    LikelihoodOptions options;
    options.solver = SolverType::kCholmod;
    radius_ = std::sqrt(40.0 / (M_PI * 2000));
    likelihood_ = std::make_unique<MarginalLikelihood>(x_, y, Kernel::Wendland(1.0, radius_, 0.01),
                                                       Modulation::kSmooth, options);
    LikelihoodEvaluation evaluation;
    std::string error;
    ASSERT_TRUE(likelihood_->Evaluate(Eigen::VectorXd::Constant(2000, 0.9), false, false,
                                      &evaluation, &error))
        << error;
    exact_ = likelihood_->factorization().InverseDiagonal();
  }
  double RelativeError(const Eigen::VectorXd& estimate) const {
    return ((estimate - exact_).array() / exact_.array()).abs().maxCoeff();
  }

  Eigen::MatrixXd x_;
  double radius_ = 0.0;
  std::unique_ptr<MarginalLikelihood> likelihood_;
  Eigen::VectorXd exact_;
};

TEST_F(ProbedDiagonalTest, ErrorFallsWithTheDistanceAndVanishesWhenEveryRowHasItsColour) {
  double previous = 1e300;
  for (double hops : {1.0, 2.0, 4.0}) {
    const DistanceColouring colouring = ColourByDistance(x_, hops * radius_);
    const double error =
        RelativeError(ProbedInverseDiagonal(likelihood_->factorization(), colouring));
    EXPECT_LT(error, previous) << hops;
    previous = error;
  }
  EXPECT_LT(previous, 1e-3);
  // A distance beyond the unit square's diagonal: one row per colour, so no cross terms.
  const DistanceColouring each = ColourByDistance(x_, 2.0);
  EXPECT_EQ(each.colours, 2000);
  EXPECT_LT(RelativeError(ProbedInverseDiagonal(likelihood_->factorization(), each)), 1e-12);
}

TEST_F(ProbedDiagonalTest, UnbiasedOverTheSigns) {
  // At one hop the cross terms are large enough to see; their mean over sign seeds goes to zero
  // as 1/sqrt(seeds), while a biased estimator's would stay.
  const DistanceColouring colouring = ColourByDistance(x_, radius_);
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(2000);
  double single = 0.0;
  const int seeds = 16;
  for (int s = 0; s < seeds; ++s) {
    ProbingOptions options;
    options.seed = 100 + s;
    const Eigen::VectorXd estimate =
        ProbedInverseDiagonal(likelihood_->factorization(), colouring, options);
    single += (estimate - exact_).squaredNorm() / seeds;
    mean += estimate / seeds;
  }
  const double mean_error = (mean - exact_).squaredNorm();
  EXPECT_GT(single, 0.0);
  // E|mean - exact|^2 = E|single - exact|^2 / seeds for an unbiased estimator.
  EXPECT_LT(mean_error, 3.0 * single / seeds);
  EXPECT_GT(mean_error, single / (3.0 * seeds));
}

TEST_F(ProbedDiagonalTest, BlocksChangeNothingAndAStopReturnsEmpty) {
  const DistanceColouring colouring = ColourByDistance(x_, 2.0 * radius_);
  ProbingOptions one, many;
  one.block = 7;
  many.block = 1000;
  const Eigen::VectorXd a = ProbedInverseDiagonal(likelihood_->factorization(), colouring, one);
  const Eigen::VectorXd b = ProbedInverseDiagonal(likelihood_->factorization(), colouring, many);
  EXPECT_LT((a - b).norm() / b.norm(), 1e-13);
  EXPECT_EQ(ProbedInverseDiagonal(likelihood_->factorization(), colouring, one, [] { return true; })
                .size(),
            0);
}

}  // namespace
}  // namespace levgp
