#include "levgp/optim/leverage_optimizer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace levgp {
namespace {

TEST(ProximalStep, StaysInTheBoxAndKeepsOneFixed) {
  for (Regularizer r : {Regularizer::kL1, Regularizer::kL2, Regularizer::kNone}) {
    Eigen::VectorXd u(6);
    u << -0.7, 0.0, 0.4, 1.0, 1.3, 2.5;
    ProximalStep(r, 0.5, 0.2, &u);
    EXPECT_GE(u.minCoeff(), 0.0) << ToString(r);
    EXPECT_LE(u.maxCoeff(), 1.0) << ToString(r);
    Eigen::VectorXd one = Eigen::VectorXd::Ones(3);
    ProximalStep(r, 0.5, 0.2, &one);
    EXPECT_EQ(one, Eigen::VectorXd::Ones(3)) << ToString(r);
  }
}

TEST(ProximalStep, L1ShrinksTowardOneByStepTimesLambda) {
  Eigen::VectorXd u(4);
  u << 0.3, 0.85, 0.95, 0.5;
  ProximalStep(Regularizer::kL1, 2.0, 0.05, &u);  // shrinkage t lambda = 0.1
  EXPECT_NEAR(u[0], 0.4, 1e-15);
  EXPECT_NEAR(u[1], 0.95, 1e-15);
  EXPECT_NEAR(u[2], 1.0, 1e-15);  // within the threshold: snapped to 1 (sparsity of g - 1)
  EXPECT_NEAR(u[3], 0.6, 1e-15);
}

TEST(ProximalStep, L2IsTheDampedAverage) {
  Eigen::VectorXd u(1);
  u << 0.2;
  ProximalStep(Regularizer::kL2, 3.0, 0.5, &u);  // (0.2 + 1.5) / 2.5
  EXPECT_NEAR(u[0], 0.68, 1e-15);
}

TEST(ProximalStep, NoneOnlyClips) {
  Eigen::VectorXd u(3);
  u << -0.5, 0.25, 1.5;
  ProximalStep(Regularizer::kNone, 10.0, 1.0, &u);
  EXPECT_EQ(u, Eigen::Vector3d(0.0, 0.25, 1.0));
}

TEST(LeverageOptimizer, DefaultOptionsAreValid) {
  std::string error;
  EXPECT_TRUE(LeverageOptimizer::Options().IsValid(&error)) << error;
  LeverageOptimizer::Options bad;
  bad.step_shrink = 1.5;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("step_shrink"), std::string::npos);
}

// f(g) = 1/2 ||g - c||^2 with c partly outside the box: the l1 solution is known in closed form,
// clip(c + lambda, 0, 1) (soft-threshold toward 1 then clip).
class Quadratic : public LeverageObjective {
 public:
  explicit Quadratic(Eigen::VectorXd c) : c_(std::move(c)) {}
  int NumParameters() const override { return static_cast<int>(c_.size()); }
  bool Evaluate(const Eigen::VectorXd& g, double* value, Eigen::VectorXd* gradient, double* lml,
                std::string*) override {
    *value = 0.5 * (g - c_).squaredNorm();
    if (gradient) *gradient = g - c_;
    if (lml) *lml = -*value;
    return true;
  }

 private:
  Eigen::VectorXd c_;
};

TEST(LeverageOptimizer, SolvesABoxConstrainedL1ProblemExactly) {
  Eigen::VectorXd c(5);
  c << -1.0, 0.2, 0.7, 0.95, 3.0;
  for (Acceleration acceleration :
       {Acceleration::kNone, Acceleration::kFista, Acceleration::kInertial}) {
    Quadratic objective(c);
    LeverageOptimizer::Options options;
    options.acceleration = acceleration;
    options.function_tolerance = 0.0;  // stop on the projected gradient, which bounds the error
    options.gradient_tolerance = 1e-9;
    Eigen::VectorXd g = Eigen::VectorXd::Constant(5, 0.5);
    LeverageOptimizer::Summary summary;
    LeverageOptimizer(Penalty{Regularizer::kL1, 0.1}, options).Minimize(&objective, &g, &summary);
    ASSERT_TRUE(summary.IsSolutionUsable()) << summary.message;
    Eigen::VectorXd expected(5);
    expected << 0.0, 0.3, 0.8, 1.0, 1.0;
    EXPECT_LT((g - expected).lpNorm<Eigen::Infinity>(), 1e-6)
        << "acceleration " << static_cast<int>(acceleration) << ": " << summary.FullReport();
    EXPECT_NEAR(summary.sparsity, 0.6, 1e-12);
    EXPECT_LE(summary.final_objective, summary.initial_objective);
  }
}

// The cost claim of the inertial and plain iterations: the gradient is taken at the iterate, whose
// factorisation the accepted trial left behind, so one gradient per iteration; FISTA needs one at
// every extrapolated point on top of the trial evaluations.
TEST(LeverageOptimizer, InertialAndPlainTakeOneGradientPerIteration) {
  Eigen::VectorXd c(6);
  c << -1.0, 0.2, 0.7, 0.95, 3.0, 0.4;
  for (Acceleration acceleration : {Acceleration::kNone, Acceleration::kInertial}) {
    Quadratic objective(c);
    LeverageOptimizer::Options options;
    options.acceleration = acceleration;
    Eigen::VectorXd g = Eigen::VectorXd::Constant(6, 0.5);
    LeverageOptimizer::Summary summary;
    LeverageOptimizer(Penalty{Regularizer::kL1, 0.1}, options).Minimize(&objective, &g, &summary);
    ASSERT_TRUE(summary.IsSolutionUsable()) << summary.message;
    ASSERT_GT(summary.iterations, 2);
    // One per accepted step (restarted iterations step from the same g with the same gradient).
    EXPECT_EQ(summary.gradient_evaluations, static_cast<int>(summary.trace.size()))
        << summary.FullReport();
  }
}

TEST(LeverageOptimizer, ReportsWhyItStopped) {
  Quadratic objective(Eigen::VectorXd::Constant(3, 0.2));
  LeverageOptimizer::Options options;
  options.max_iterations = 1;
  options.gradient_tolerance = 0.0;
  options.function_tolerance = 0.0;
  Eigen::VectorXd g = Eigen::VectorXd::Ones(3);
  LeverageOptimizer::Summary summary;
  LeverageOptimizer(Penalty{Regularizer::kL1, 0.1}, options).Minimize(&objective, &g, &summary);
  EXPECT_EQ(summary.termination, LeverageOptimizer::Termination::kMaxIterations);
  EXPECT_EQ(summary.iterations, 1);
  EXPECT_EQ(summary.trace.size(), 1u);
  EXPECT_NE(summary.BriefReport().find("max_iterations"), std::string::npos);
}

}  // namespace
}  // namespace levgp
