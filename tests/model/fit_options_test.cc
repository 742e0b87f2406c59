#include "levgp/model/fit_options.h"

#include <gtest/gtest.h>

#include <string>

namespace levgp {
namespace {

TEST(FitOptions, DefaultsAreValidAndOneLambdaServesEveryMethod) {
  const FitOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error)) << error;
  EXPECT_EQ(options.search.penalty.lambda, kDefaultLambda);
  EXPECT_EQ(options.search.penalty.regularizer, Regularizer::kL1);
  EXPECT_TRUE(options.model.centre_outputs);
}

TEST(FitOptions, PassesItsGroupsAndSharedSettingsDownOnce) {
  FitOptions options;
  options.seed = 17;
  options.should_stop = [] { return false; };
  options.search.method = FitMethod::kProximal;
  options.search.penalty = {Regularizer::kL2, 0.5};
  options.hyperparameters.subsample = 300;
  options.resume.search_stage = 2;
  options.robust_start.final_refit = false;
  const RobustFit::Options strategy = options.StrategyOptions();
  EXPECT_EQ(strategy.search.method, FitMethod::kProximal);
  EXPECT_EQ(strategy.search.penalty.regularizer, Regularizer::kL2);
  EXPECT_EQ(strategy.search.penalty.lambda, 0.5);
  EXPECT_EQ(strategy.hyperparameters.subsample, 300);
  EXPECT_EQ(strategy.resume.search_stage, 2);
  EXPECT_FALSE(strategy.robust_start.final_refit);
  const FitControl control = options.Control();
  EXPECT_EQ(control.seed, 17u);
  EXPECT_TRUE(static_cast<bool>(control.should_stop));
  EXPECT_EQ(control.callback, nullptr);
}

// A nested component's copy of a setting the fit sets from one place would be overwritten without
// a word: it is refused, naming where the setting belongs.
TEST(FitOptions, RefusesNestedCopiesOfSharedSettings) {
  auto refused = [](const FitOptions& options, const std::string& where) {
    std::string error;
    EXPECT_FALSE(options.IsValid(&error)) << where;
    EXPECT_NE(error.find(where), std::string::npos) << error;
  };
  FitOptions stop;
  stop.search.flip.should_stop = [] { return true; };
  refused(stop, "set should_stop");
  FitOptions round;
  round.search.proximal.on_iterate = [](const Eigen::VectorXd&) {};
  refused(round, "set callback");
  FitOptions progress;
  progress.search.flip.progress = [](int, int, double, int, double) {};
  refused(progress, "set callback");
  FitOptions threads;
  threads.likelihood.vecchia.threads = 2;
  refused(threads, "set likelihood.threads");
}

TEST(FitOptions, TheFlipSearchNeedsTheL1Penalty) {
  FitOptions options;
  options.search.penalty.regularizer = Regularizer::kL2;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("l1"), std::string::npos) << error;
  options.search.method = FitMethod::kProximal;
  EXPECT_TRUE(options.IsValid(&error)) << error;
}

}  // namespace
}  // namespace levgp
