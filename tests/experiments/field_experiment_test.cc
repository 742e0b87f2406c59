#include "levgp/experiments/field_experiment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "levgp/experiments/field.h"

namespace levgp {
namespace {

const std::string kDatasets = std::string(LEVGP_SOURCE_DIR) + "/datasets";

TEST(FieldMetrics, RmseOnAHandMadeCase) {
  Eigen::VectorXd a(4), b(4);
  a << 1, 2, 3, 4;
  b << 1, 0, 3, 8;  // errors 0, 2, 0, -4: mean square 5
  EXPECT_DOUBLE_EQ(Rmse(a, b), std::sqrt(5.0));
  EXPECT_DOUBLE_EQ(Rmse(a, a), 0.0);
}

TEST(FieldMetrics, DetectionScoresOnAHandMadeCase) {
  Eigen::VectorXd leverage(6);
  leverage << 0.0, 0.2, 0.9, 1.0, 0.4, 1.0;  // flagged (< 0.5): 0, 1, 4
  const std::vector<bool> outlier = {true, false, true, false, true, false};
  double recall = 0, precision = 0;
  DetectionScores(leverage, outlier, 0.5, &recall, &precision);
  EXPECT_DOUBLE_EQ(recall, 2.0 / 3.0);     // outliers 0, 2, 4; found 0, 4
  EXPECT_DOUBLE_EQ(precision, 2.0 / 3.0);  // flagged 0, 1, 4; true 0, 4
  DetectionScores(Eigen::VectorXd::Ones(6), outlier, 0.5, &recall, &precision);
  EXPECT_DOUBLE_EQ(recall, 0.0);
  EXPECT_DOUBLE_EQ(precision, 1.0);  // nothing flagged: no false alarm
}

TEST(FieldMetrics, MeanAndStandardError) {
  double mean = 0, se = 0;
  MeanAndStandardError({1.0, 2.0, 3.0, 6.0}, &mean, &se);
  EXPECT_DOUBLE_EQ(mean, 3.0);
  // Sample variance (4 + 1 + 0 + 9) / 3 = 14/3; se = sqrt(14/3 / 4).
  EXPECT_NEAR(se, std::sqrt(14.0 / 12.0), 1e-15);
  MeanAndStandardError({5.0}, &mean, &se);
  EXPECT_DOUBLE_EQ(mean, 5.0);
  EXPECT_DOUBLE_EQ(se, 0.0);
}

TEST(FieldExperiment, RunSeedsAreDistinctAndStable) {
  std::set<std::uint64_t> seeds;
  for (int r = 0; r < 7; ++r)
    for (int run = 0; run < 150; ++run) seeds.insert(RunSeed(1, r, run));
  EXPECT_EQ(seeds.size(), 7u * 150u);
  EXPECT_EQ(RunSeed(1, 2, 3), RunSeed(1, 2, 3));
  EXPECT_NE(RunSeed(1, 2, 3), RunSeed(2, 2, 3));
  EXPECT_NE(RunSeed(1, 2, 3), RunSeed(1, 3, 2));
}

TEST(FieldExperiment, SyntheticGeneratorIsDeterministic) {
  FieldOptions options;
  options.outlier_rate = 0.15;
  options.seed = RunSeed(7, 1, 2);
  const FieldProblem a = MakeFieldProblem(options), b = MakeFieldProblem(options);
  EXPECT_EQ(a.inputs, b.inputs);
  EXPECT_EQ(a.outputs, b.outputs);
  EXPECT_EQ(a.is_outlier, b.is_outlier);
  EXPECT_EQ(a.grid_truth, b.grid_truth);
  int outliers = 0;
  for (bool o : a.is_outlier) outliers += o;
  EXPECT_EQ(outliers, 30);
}

TEST(FieldExperiment, RealFieldsAreStandardisedAndDrawnDeterministically) {
  for (RealField field : {RealField::kJura, RealField::kMeuse, RealField::kWalker}) {
    SCOPED_TRACE(ToString(field));
    RealFieldData data;
    std::string error;
    ASSERT_TRUE(LoadRealField(field, kDatasets, &data, &error)) << error;
    EXPECT_GE(data.pool_inputs.minCoeff(), 0.0);
    EXPECT_LE(data.pool_inputs.maxCoeff(), 1.0);
    const FieldProblem a = MakeRealFieldProblem(data, 100, 0.2, 11);
    const FieldProblem b = MakeRealFieldProblem(data, 100, 0.2, 11);
    EXPECT_EQ(a.inputs, b.inputs);
    EXPECT_EQ(a.outputs, b.outputs);
    EXPECT_EQ(a.is_outlier, b.is_outlier);
    int outliers = 0;
    for (bool o : a.is_outlier) outliers += o;
    EXPECT_EQ(outliers, 20);
    // Every reading is a value of the field somewhere: outliers read another pool point.
    for (int i = 0; i < 100; ++i) {
      bool found = false;
      for (Eigen::Index k = 0; k < data.pool_values.size() && !found; ++k)
        found = data.pool_values[k] == a.outputs(i, 0);
      EXPECT_TRUE(found);
    }
    if (field == RealField::kMeuse) {
      EXPECT_EQ(a.grid_inputs.rows(), 55);  // 155 sites, 100 sensors, the rest held out
    }
  }
  RealFieldData jura;
  std::string error;
  ASSERT_TRUE(LoadRealField(RealField::kJura, kDatasets, &jura, &error));
  Eigen::VectorXd all(jura.pool_values.size() + jura.reference_values.size());
  all << jura.pool_values, jura.reference_values;
  EXPECT_NEAR(all.mean(), 0.0, 1e-12);
  EXPECT_NEAR((all.array() - all.mean()).square().mean(), 1.0, 1e-12);
  EXPECT_EQ(jura.reference_inputs.rows(), 100);
}

TEST(FieldExperiment, OptionsAreValidatedWithTheBadField) {
  FieldExperimentOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error)) << error;
  options.methods = {"LfD-GP", "NoSuchMethod"};
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("NoSuchMethod"), std::string::npos);
  options.methods.clear();
  options.outlier_rates = {0.1, 1.5};
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("outlier_rates"), std::string::npos);
}

// Every number but the seconds is the same whatever the thread count.
TEST(FieldExperiment, ResultsDoNotDependOnTheThreadCount) {
  FieldExperimentOptions options;
  options.runs = 2;
  options.sensors = 80;
  options.outlier_rates = {0.0, 0.2};
  options.methods = {"RLfD-bin", "LfD-GP", "LfD-kNN", "LfD-Ref"};
  options.progress = false;
  FieldExperimentResult one, two;
  std::string error;
  options.threads = 1;
  ASSERT_TRUE(RunFieldExperiment(options, &one, &error)) << error;
  options.threads = 3;
  ASSERT_TRUE(RunFieldExperiment(options, &two, &error)) << error;
  ASSERT_EQ(one.records.size(), 2u * 2u * 4u);
  ASSERT_EQ(one.records.size(), two.records.size());
  for (size_t k = 0; k < one.records.size(); ++k) {
    const FieldRunRecord &a = one.records[k], &b = two.records[k];
    EXPECT_EQ(a.method, b.method);
    EXPECT_TRUE(a.success) << a.method << ": " << a.error;
    EXPECT_EQ(a.rmse, b.rmse) << a.method;
    EXPECT_EQ(a.sparsity, b.sparsity);
    EXPECT_EQ(a.recall, b.recall);
    EXPECT_EQ(a.precision, b.precision);
  }
  // The oracle's detection is perfect by construction.
  for (const FieldRunRecord& r : one.records) {
    if (r.method != "LfD-Ref") continue;
    EXPECT_EQ(r.recall, 1.0);
    EXPECT_EQ(r.precision, 1.0);
  }
}

// --fixed-hyper: every learner gets InitialKernel of the run's data and fits no hyperparameters, so
// the plain GP's error differs from the fitted one and the run is still deterministic.
TEST(FieldExperiment, FixedHyperparametersAreTheDataDrivenStart) {
  FieldExperimentOptions options;
  options.runs = 1;
  options.sensors = 120;
  options.outlier_rates = {0.1};
  options.methods = {"LfD-GP", "RLfD-bin"};
  options.progress = false;
  options.threads = 1;
  FieldExperimentResult fitted, fixed, again;
  std::string error;
  ASSERT_TRUE(RunFieldExperiment(options, &fitted, &error)) << error;
  options.fit_hyperparameters = false;
  ASSERT_TRUE(RunFieldExperiment(options, &fixed, &error)) << error;
  ASSERT_TRUE(RunFieldExperiment(options, &again, &error)) << error;
  ASSERT_EQ(fixed.records.size(), 2u);
  for (size_t k = 0; k < fixed.records.size(); ++k) {
    EXPECT_TRUE(fixed.records[k].success) << fixed.records[k].error;
    EXPECT_NE(fixed.records[k].rmse, fitted.records[k].rmse) << fixed.records[k].method;
    EXPECT_EQ(fixed.records[k].rmse, again.records[k].rmse);
  }
}

// The claim, on a small field run (n = 200, 20% outliers): the robust fit reconstructs the
// field better than the plain GP on all the data.
TEST(FieldExperiment, RobustFitBeatsTheNoisyGpAtTwentyPercentOutliers) {
  FieldExperimentOptions options;
  options.runs = 4;
  options.sensors = 200;
  options.outlier_rates = {0.2};
  options.methods = {"RLfD-bin", "LfD-GP"};
  options.progress = false;
  options.seed = 5;
  FieldExperimentResult result;
  std::string error;
  ASSERT_TRUE(RunFieldExperiment(options, &result, &error)) << error;
  ASSERT_EQ(result.summary.size(), 2u);
  const SummaryRow& robust = result.summary[0];
  const SummaryRow& plain = result.summary[1];
  ASSERT_EQ(robust.runs, 4);
  ASSERT_EQ(plain.runs, 4);
  EXPECT_LT(robust.mean[0], plain.mean[0]);
}

}  // namespace
}  // namespace levgp
