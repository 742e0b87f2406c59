#include "levgp/experiments/navigation.h"

#include <gtest/gtest.h>

#include <cmath>

namespace levgp {
namespace {

constexpr double kPi = 3.14159265358979323846;

// reward(x, y) = x on the unit square, tabulated exactly (bilinear interpolation is exact on it).
RewardMap IncreasingInX() {
  Eigen::MatrixXd values(11, 11);
  for (int a = 0; a < 11; ++a) values.row(a).setConstant(a / 10.0);
  return RewardMap(values);
}

TEST(Navigation, DiscountedReturnOfAHandMadeTrajectory) {
  EXPECT_DOUBLE_EQ(DiscountedReturn({1.0, 2.0, 3.0}, 0.5), 1.0 + 1.0 + 0.75);
  EXPECT_DOUBLE_EQ(DiscountedReturn({}, 0.9), 0.0);
}

TEST(Navigation, UnicycleTurnsThenMovesAndStopsAtWalls) {
  const UnicycleState s = StepUnicycle({0.5, 0.5, 0.0}, 0.1, kPi / 2, 1.0);
  EXPECT_NEAR(s.heading, kPi / 2, 1e-15);
  EXPECT_NEAR(s.x, 0.5, 1e-15);
  EXPECT_NEAR(s.y, 0.6, 1e-15);
  const UnicycleState wall = StepUnicycle({0.95, 0.5, 0.0}, 0.1, 0.0, 1.0);
  EXPECT_DOUBLE_EQ(wall.x, 1.0);
}

TEST(Navigation, RewardMapInterpolatesBilinearly) {
  Eigen::MatrixXd values(3, 3);
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) values(a, b) = 2.0 * a / 2.0 - 3.0 * b / 2.0 + 1.0;  // 2x - 3y + 1
  const RewardMap map(values);
  EXPECT_NEAR(map(0.3, 0.7), 2 * 0.3 - 3 * 0.7 + 1, 1e-14);
  EXPECT_NEAR(map(1.0, 1.0), 0.0, 1e-14);
  EXPECT_NEAR(map(2.0, -1.0), map(1.0, 0.0), 1e-14);  // clamped
}

// On a reward increasing along +x, the best plan from a +x heading drives straight at top speed.
TEST(Navigation, ExhaustivePlannerFindsTheKnownOptimum) {
  const RewardMap reward = IncreasingInX();
  UnicycleOptions options;
  const PlannedAction a = PlanExhaustive(reward, {0.3, 0.5, 0.0}, options);
  EXPECT_DOUBLE_EQ(a.v, 0.08);
  EXPECT_DOUBLE_EQ(a.w, 0.0);
  // Three straight steps of 0.08: rewards 0.38, 0.46, 0.54, discounted by 0.9.
  EXPECT_NEAR(a.value, 0.38 + 0.9 * 0.46 + 0.81 * 0.54, 1e-12);
  // Heading +y: the planner turns right (negative w) towards +x.
  const PlannedAction turn = PlanExhaustive(reward, {0.3, 0.5, kPi / 2}, options);
  EXPECT_LT(turn.w, 0.0);
}

TEST(Navigation, RolloutOfAConstantPolicyMatchesTheHandComputedReturn) {
  const RewardMap reward = IncreasingInX();
  UnicycleOptions options;
  const Policy straight = [](const Eigen::MatrixXd& s, Eigen::MatrixXd* a, std::string*) {
    a->resize(s.rows(), 2);
    a->col(0).setConstant(1.0);  // clipped to 0.08
    a->col(1).setZero();
    return true;
  };
  Eigen::MatrixXd starts(1, 3);
  starts << 0.2, 0.5, 0.0;
  double mean_return = 0.0;
  std::vector<std::vector<UnicycleState>> paths;
  std::string error;
  ASSERT_TRUE(Rollout(reward, straight, starts, 3, options, &mean_return, &paths, &error));
  EXPECT_NEAR(mean_return, 0.28 + 0.9 * 0.36 + 0.81 * 0.44, 1e-12);
  ASSERT_EQ(paths[0].size(), 4u);
  EXPECT_NEAR(paths[0].back().x, 0.44, 1e-12);
}

TEST(Navigation, ProblemGeneratorIsDeterministic) {
  NavigationOptions options;
  options.trajectories = 10;
  options.outlier_rate = 0.3;
  options.evaluation_starts = 5;
  options.seed = 42;
  const NavigationProblem a = MakeNavigationProblem(options);
  const NavigationProblem b = MakeNavigationProblem(options);
  EXPECT_EQ(a.states, b.states);
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.is_outlier, b.is_outlier);
  EXPECT_EQ(a.starts, b.starts);
  EXPECT_EQ(a.reward.values(), b.reward.values());
  ASSERT_EQ(a.states.rows(), 50);
  int outliers = 0;
  for (bool o : a.is_outlier) outliers += o;
  EXPECT_EQ(outliers, 3 * 5);  // three whole trajectories
  // Inlier actions are the expert's on the true map.
  for (Eigen::Index i = 0; i < a.states.rows(); ++i) {
    if (a.is_outlier[i]) continue;
    const PlannedAction p = PlanExhaustive(
        a.reward, {a.states(i, 0), a.states(i, 1), a.states(i, 2)}, options.unicycle);
    EXPECT_EQ(p.v, a.actions(i, 0));
    EXPECT_EQ(p.w, a.actions(i, 1));
  }
}

TEST(Navigation, ExperimentDoesNotDependOnTheThreadCount) {
  NavigationExperimentOptions options;
  options.runs = 2;
  options.outlier_rates = {0.0, 0.3};
  options.methods = {"LfD-GP", "LfD-kNN", "LfD-Ref"};
  options.problem.trajectories = 10;
  options.problem.evaluation_starts = 10;
  options.problem.horizon = 5;
  options.progress = false;
  NavigationExperimentResult one, two;
  std::string error;
  options.threads = 1;
  ASSERT_TRUE(RunNavigationExperiment(options, &one, &error)) << error;
  options.threads = 2;
  ASSERT_TRUE(RunNavigationExperiment(options, &two, &error)) << error;
  ASSERT_EQ(one.records.size(), 2u * 2u * 3u);
  for (size_t k = 0; k < one.records.size(); ++k) {
    EXPECT_TRUE(one.records[k].success) << one.records[k].method << ": " << one.records[k].error;
    EXPECT_EQ(one.records[k].expected_reward, two.records[k].expected_reward);
    EXPECT_EQ(one.records[k].expert_reward, two.records[k].expert_reward);
    EXPECT_EQ(one.records[k].sparsity, two.records[k].sparsity);
  }
  // Summary: three methods and the expert per rate.
  EXPECT_EQ(one.summary.size(), 2u * 4u);
  EXPECT_EQ(one.summary[3].method, "Expert");
}

// Detection per demonstration: the oracle drops exactly the outlier trajectories, the plain GP
// none (recall 0, precision 1 by the no-flag convention); without outliers recall is 1.
TEST(Navigation, DetectionIsAlsoScoredPerTrajectory) {
  NavigationExperimentOptions options;
  options.runs = 1;
  options.outlier_rates = {0.0, 0.3};
  options.methods = {"LfD-GP", "LfD-Ref"};
  options.problem.trajectories = 10;
  options.problem.evaluation_starts = 5;
  options.problem.horizon = 3;
  options.progress = false;
  NavigationExperimentResult result;
  std::string error;
  ASSERT_TRUE(RunNavigationExperiment(options, &result, &error)) << error;
  for (const NavigationRunRecord& r : result.records) {
    ASSERT_TRUE(r.success) << r.method << ": " << r.error;
    const bool oracle = r.method == "LfD-Ref";
    EXPECT_EQ(r.trajectory_recall, r.outlier_rate == 0.0 || oracle ? 1.0 : 0.0) << r.method;
    EXPECT_EQ(r.trajectory_precision, 1.0) << r.method;
  }
  ASSERT_EQ(result.summary.front().mean.size(), 7u);
}

// The kinds of bad demonstrations: inliers are the same whatever the kinds; an adversary plans on
// the negated map; a novice plans one step ahead on the right map with a perturbed turn rate.
TEST(Navigation, OutlierKindsMakeTheirDemonstrations) {
  NavigationOptions options;
  options.trajectories = 12;
  options.outlier_rate = 0.5;
  options.seed = 9;
  const NavigationProblem other = MakeNavigationProblem(options);
  options.outlier_kinds = {DemonstrationFault::kAdversary, DemonstrationFault::kNovice};
  const NavigationProblem mixed = MakeNavigationProblem(options);
  ASSERT_EQ(mixed.is_outlier, other.is_outlier);
  const RewardMap negated(-mixed.reward.values());
  UnicycleOptions one_step = options.unicycle;
  one_step.lookahead = 1;
  int adversaries = 0, novices = 0, perturbed = 0;
  std::vector<int> kind_of(options.trajectories, -1);  // 0 adversary, 1 novice, by first action
  for (Eigen::Index i = 0; i < mixed.states.rows(); ++i) {
    const UnicycleState state{mixed.states(i, 0), mixed.states(i, 1), mixed.states(i, 2)};
    if (!mixed.is_outlier[i]) {
      EXPECT_EQ(mixed.states.row(i), other.states.row(i));
      EXPECT_EQ(mixed.actions.row(i), other.actions.row(i));
      continue;
    }
    const int t = mixed.trajectory[i];
    const PlannedAction adversary = PlanExhaustive(negated, state, options.unicycle);
    const PlannedAction novice = PlanExhaustive(mixed.reward, state, one_step);
    if (kind_of[t] < 0)
      kind_of[t] = mixed.actions(i, 0) == adversary.v && mixed.actions(i, 1) == adversary.w ? 0 : 1;
    if (kind_of[t] == 0) {
      ++adversaries;
      EXPECT_EQ(mixed.actions(i, 0), adversary.v);
      EXPECT_EQ(mixed.actions(i, 1), adversary.w);
    } else {
      ++novices;
      EXPECT_EQ(mixed.actions(i, 0), novice.v);
      EXPECT_GE(mixed.actions(i, 1), -M_PI / 4.0);
      EXPECT_LE(mixed.actions(i, 1), M_PI / 4.0);
      perturbed += mixed.actions(i, 1) != novice.w;
    }
  }
  EXPECT_EQ(adversaries, 3 * options.steps);
  EXPECT_EQ(novices, 3 * options.steps);
  EXPECT_GT(perturbed, novices / 2);
  DemonstrationFault parsed;
  EXPECT_TRUE(DemonstrationFaultFromString("novice", &parsed));
  EXPECT_EQ(parsed, DemonstrationFault::kNovice);
  EXPECT_FALSE(DemonstrationFaultFromString("bad", &parsed));
}

}  // namespace
}  // namespace levgp
