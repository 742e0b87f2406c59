#include "levgp/experiments/robustness.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <map>
#include <random>
#include <sstream>

#include "support/temp_dir.h"

namespace levgp {
namespace {

const std::string kDatasets = std::string(LEVGP_SOURCE_DIR) + "/datasets";

BatteryData Load(BatteryDataset dataset) {
  BatteryData data;
  std::string error;
  EXPECT_TRUE(LoadBatteryData(dataset, kDatasets, &data, &error)) << error;
  return data;
}

int Count(const std::vector<bool>& flags) {
  int count = 0;
  for (bool f : flags) count += f ? 1 : 0;
  return count;
}

double PopulationSd(const Eigen::VectorXd& v) {
  return std::sqrt((v.array() - v.mean()).square().mean());
}

TEST(Robustness, NamesRoundTrip) {
  for (Contamination type : AllContaminations()) {
    Contamination back = Contamination::kNone;
    ASSERT_TRUE(FromString(ToString(type), &back));
    EXPECT_EQ(back, type);
  }
  for (BatteryDataset dataset : AllBatteryDatasets()) {
    BatteryDataset back = BatteryDataset::kSynthetic;
    ASSERT_TRUE(FromString(ToString(dataset), &back));
    EXPECT_EQ(back, dataset);
  }
  Contamination type;
  BatteryDataset dataset;
  EXPECT_FALSE(FromString("spike", &type));
  EXPECT_FALSE(FromString("mars", &dataset));
}

TEST(Robustness, EachTypeContaminatesExactlyRoundRateN) {
  for (BatteryDataset dataset : {BatteryDataset::kSynthetic, BatteryDataset::kJura}) {
    const BatteryData data = Load(dataset);
    for (int n : {60, 200}) {
      const CleanProblem clean = MakeCleanProblem(data, n, 11);
      ASSERT_EQ(clean.problem.inputs.rows(), n);
      for (Contamination type : AllContaminations()) {
        for (double rate : {0.0, 0.01, 0.05, 0.1, 0.3, 0.49}) {
          const ContaminatedProblem c = Contaminate(clean, type, rate, 5);
          const int expected =
              type == Contamination::kNone ? 0 : static_cast<int>(std::lround(rate * n));
          SCOPED_TRACE(std::string(ToString(dataset)) + " " + ToString(type) + " n " +
                       std::to_string(n) + " rate " + std::to_string(rate));
          EXPECT_EQ(Count(c.problem.is_outlier), expected);
          EXPECT_EQ(c.contaminated, expected);
          EXPECT_DOUBLE_EQ(c.natural_sd, PopulationSd(clean.problem.outputs.col(0)));
          for (int i = 0; i < n; ++i) {
            EXPECT_DOUBLE_EQ(c.problem.outputs(i, 0), clean.problem.outputs(i, 0) + c.offset[i]);
            if (!c.problem.is_outlier[i]) {
              EXPECT_EQ(c.offset[i], 0.0);
            }
          }
          // The reference is never touched.
          EXPECT_EQ(c.problem.grid_truth, clean.problem.grid_truth);
        }
      }
    }
  }
}

TEST(Robustness, MagnitudesAreAsDocumented) {
  const BatteryData data = Load(BatteryDataset::kSynthetic);
  const CleanProblem clean = MakeCleanProblem(data, 200, 3);
  const double sd = PopulationSd(clean.problem.outputs.col(0));
  const ContaminatedProblem spikes = Contaminate(clean, Contamination::kSpikes, 0.3, 9);
  const ContaminatedProblem shift = Contaminate(clean, Contamination::kShift, 0.3, 9);
  const ContaminatedProblem field = Contaminate(clean, Contamination::kField, 0.3, 9);
  int positive = 0, negative = 0;
  for (int i = 0; i < 200; ++i) {
    if (spikes.problem.is_outlier[i]) {
      EXPECT_GE(std::abs(spikes.offset[i]), 5.0 * sd);
      EXPECT_LE(std::abs(spikes.offset[i]), 50.0 * sd);
      (spikes.offset[i] > 0 ? positive : negative)++;
    }
    if (shift.problem.is_outlier[i]) {
      EXPECT_LE(shift.offset[i], -3.0 * sd);
      EXPECT_GE(shift.offset[i], -15.0 * sd);
    }
    if (field.problem.is_outlier[i]) {
      EXPECT_DOUBLE_EQ(field.problem.outputs(i, 0), clean.field_readings[i]);
    }
  }
  EXPECT_GT(positive, 10);  // Both signs, about half each of 60.
  EXPECT_GT(negative, 10);
}

TEST(Robustness, BlobsAreSpatiallyClusteredWithOneOffsetEach) {
  const BatteryData data = Load(BatteryDataset::kSynthetic);
  const CleanProblem clean = MakeCleanProblem(data, 200, 4);
  const double sd = PopulationSd(clean.problem.outputs.col(0));
  const ContaminatedProblem c = Contaminate(clean, Contamination::kBlobs, 0.3, 21);
  std::map<int, std::vector<int>> blobs;
  for (int i = 0; i < 200; ++i) {
    EXPECT_EQ(c.blob[i] >= 0, static_cast<bool>(c.problem.is_outlier[i]));
    if (c.blob[i] >= 0) blobs[c.blob[i]].push_back(i);
  }
  ASSERT_GE(blobs.size(), 3u);  // 60 sensors in blobs of at most 20.
  const Eigen::MatrixXd& x = c.problem.inputs;
  const auto mean_pair_distance = [&](const std::vector<int>& members) {
    double sum = 0.0;
    int pairs = 0;
    for (size_t a = 0; a < members.size(); ++a)
      for (size_t b = a + 1; b < members.size(); ++b, ++pairs)
        sum += (x.row(members[a]) - x.row(members[b])).norm();
    return pairs > 0 ? sum / pairs : 0.0;
  };
  std::mt19937_64 engine(1);
  std::uniform_int_distribution<int> any(0, 199);
  double blob_spread = 0.0, random_spread = 0.0;
  for (const auto& [id, members] : blobs) {
    const bool last = id == static_cast<int>(blobs.size()) - 1;
    EXPECT_LE(members.size(), 20u);
    if (!last) {
      EXPECT_GE(members.size(), 5u);
    }
    const double offset = c.offset[members[0]];
    EXPECT_GE(std::abs(offset), 3.0 * sd);
    EXPECT_LE(std::abs(offset), 15.0 * sd);
    for (int i : members) EXPECT_EQ(c.offset[i], offset);
    std::vector<int> random(members.size());
    for (int& i : random) i = any(engine);
    blob_spread += mean_pair_distance(members);
    random_spread += mean_pair_distance(random);
  }
  // Neighbours: a blob of 5-20 of 200 uniform sensors spans a fraction of the square.
  EXPECT_LT(blob_spread, 0.5 * random_spread);
}

TEST(Robustness, DeterministicInTheSeed) {
  for (BatteryDataset dataset : {BatteryDataset::kSynthetic, BatteryDataset::kMeuse}) {
    const BatteryData data = Load(dataset);
    const CleanProblem a = MakeCleanProblem(data, 80, 17), b = MakeCleanProblem(data, 80, 17);
    EXPECT_EQ(a.problem.inputs, b.problem.inputs);
    EXPECT_EQ(a.problem.outputs, b.problem.outputs);
    EXPECT_EQ(a.field_readings, b.field_readings);
    EXPECT_EQ(a.problem.grid_truth, b.problem.grid_truth);
    const CleanProblem other = MakeCleanProblem(data, 80, 18);
    EXPECT_NE(a.problem.inputs, other.problem.inputs);
    for (Contamination type : AllContaminations()) {
      if (type == Contamination::kNone) continue;
      const ContaminatedProblem x = Contaminate(a, type, 0.2, 3), y = Contaminate(a, type, 0.2, 3);
      EXPECT_EQ(x.problem.outputs, y.problem.outputs);
      EXPECT_EQ(x.problem.is_outlier, y.problem.is_outlier);
      const ContaminatedProblem z = Contaminate(a, type, 0.2, 4);
      EXPECT_NE(x.problem.outputs, z.problem.outputs) << ToString(type);
    }
  }
}

TEST(Robustness, SmallDataSetsHoldOutAThirdAndReplicateWithJitter) {
  const BatteryData data = Load(BatteryDataset::kPm10);
  ASSERT_EQ(data.real.pool_inputs.rows(), 68);
  const CleanProblem clean = MakeCleanProblem(data, 200, 2);
  EXPECT_EQ(clean.problem.grid_inputs.rows(), 23);  // round(68 / 3)
  EXPECT_EQ(clean.distinct_sites, 45);
  ASSERT_EQ(clean.problem.inputs.rows(), 200);
  // Replica i copies sensor i mod 45: the same reading, a nearby place, not the same place.
  for (int i = 45; i < 200; ++i) {
    EXPECT_EQ(clean.problem.outputs(i, 0), clean.problem.outputs(i % 45, 0));
    const double moved = (clean.problem.inputs.row(i) - clean.problem.inputs.row(i % 45)).norm();
    EXPECT_GT(moved, 0.0);
    EXPECT_LT(moved, 0.05);
  }
  // No sensor sits on a reference site.
  for (int i = 0; i < 45; ++i)
    for (int k = 0; k < 23; ++k)
      EXPECT_NE(clean.problem.inputs.row(i), clean.problem.grid_inputs.row(k));
  // Fewer sensors than sites: a subsample, no replicas.
  EXPECT_EQ(MakeCleanProblem(data, 30, 2).distinct_sites, 30);
}

TEST(Robustness, OptionsNameTheBadValue) {
  std::string error;
  RobustnessOptions options;
  EXPECT_TRUE(options.IsValid(&error)) << error;
  options.rates = {0.1, 0.5};
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("0.5"), std::string::npos) << error;
  options.rates = {-0.1};
  EXPECT_FALSE(options.IsValid(&error));
  options = RobustnessOptions();
  options.datasets.clear();
  EXPECT_FALSE(options.IsValid(&error));
  options = RobustnessOptions();
  options.methods = {"LfD-GP", "LfD-Nope"};
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("LfD-Nope"), std::string::npos) << error;
}

TEST(Robustness, SummaryCountsAndRatiosAreRight) {
  RobustnessOptions options;
  options.datasets = {BatteryDataset::kSynthetic, BatteryDataset::kPm10};
  options.types = {Contamination::kSpikes, Contamination::kShift};
  options.rates = {0.0, 0.1};
  options.runs = 2;
  options.sensors = 40;
  options.methods = {"LfD-GP", "LfD-Ref"};
  options.datasets_dir = kDatasets;
  options.threads = 1;
  options.progress = false;
  RobustnessResult result;
  std::string error;
  ASSERT_TRUE(RunRobustnessExperiment(options, &result, &error)) << error;
  // Cells: (none, 0) because 0 is a rate, then spikes and shift at 0.1.
  ASSERT_EQ(result.records.size(), 2u * 3u * 2u * 2u);
  ASSERT_EQ(result.summary.size(), 2u * 3u * 2u);
  for (const RobustnessSummaryRow& row : result.summary) {
    EXPECT_EQ(row.runs, 2);
    EXPECT_EQ(row.failures, 0);
    EXPECT_EQ(row.type == Contamination::kNone, row.rate == 0.0);
    if (row.method == "LfD-GP") {
      EXPECT_DOUBLE_EQ(row.mean[1], 1.0);  // ratio to itself
    }
    if (row.method == "LfD-Ref") {
      EXPECT_DOUBLE_EQ(row.mean[2], 1.0);
      EXPECT_DOUBLE_EQ(row.mean[3], 1.0);  // oracle recall
      EXPECT_DOUBLE_EQ(row.mean[5], 0.0);  // no false alarm
    }
  }
  for (const RobustnessRecord& r : result.records) {
    EXPECT_EQ(r.contaminated, r.type == Contamination::kNone ? 0 : 4);
    EXPECT_EQ(r.distinct_sites, 40);  // PM10 has 45 sensor sites: a subsample.
  }
  // The summary's mean is the mean of the records.
  const RobustnessSummaryRow& row = result.summary[2];  // synthetic, spikes 0.1, LfD-GP
  ASSERT_EQ(row.type, Contamination::kSpikes);
  ASSERT_EQ(row.method, "LfD-GP");
  double sum = 0.0;
  for (const RobustnessRecord& r : result.records)
    if (r.dataset == row.dataset && r.type == row.type && r.method == row.method) sum += r.rmse;
  EXPECT_NEAR(row.mean[0], sum / 2.0, 1e-12);
  // The same numbers on two threads.
  options.threads = 2;
  RobustnessResult parallel;
  ASSERT_TRUE(RunRobustnessExperiment(options, &parallel, &error)) << error;
  ASSERT_EQ(parallel.records.size(), result.records.size());
  for (size_t k = 0; k < result.records.size(); ++k)
    EXPECT_EQ(parallel.records[k].rmse, result.records[k].rmse);
}

class RobustnessCliTest : public testing_support::TempDirTest {
 protected:
  RobustnessCliTest() : TempDirTest("levgp_robustness") {}
  int Run(const std::string& args, std::string* err) {
    const std::string command = std::string("'") + LEVGP_CLI_PATH + "' experiment robustness " +
                                args + " --datasets-dir '" + kDatasets + "' >'" + Path("out.txt") +
                                "' 2>'" + Path("err.txt") + "'";
    const int status = std::system(command.c_str());
    *err = ReadText(Path("err.txt"));
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  static int Lines(const std::string& text) {
    int lines = 0;
    for (char ch : text) lines += ch == '\n' ? 1 : 0;
    return lines;
  }
};

TEST_F(RobustnessCliTest, TinyRunWritesTheCsvs) {
  std::string err;
  const std::string out = Path("battery");
  ASSERT_EQ(Run("--datasets synthetic,meuse --types none,blobs --rates 0,0.1 --runs 2 --n 60 "
                "--methods LfD-GP,LfD-Trim --threads 2 --quiet --out '" +
                    out + "'",
                &err),
            0)
      << err;
  const std::string runs = ReadText(out + "/runs.csv");
  const std::string summary = ReadText(out + "/summary.csv");
  // 2 data sets x 2 cells x 2 runs x 2 methods; 2 x 2 x 2 summary rows.
  EXPECT_EQ(Lines(runs), 1 + 16);
  EXPECT_EQ(Lines(summary), 1 + 8);
  EXPECT_EQ(runs.rfind("dataset,type,rate,run,method,", 0), 0u);
  EXPECT_NE(summary.find("meuse,blobs,0.10000000000000001,LfD-Trim,2,0,"), std::string::npos)
      << summary;
  for (const std::string& name : ListDir(out))
    EXPECT_EQ(name.find(".tmp"), std::string::npos) << name;  // No temporary file left.
}

TEST_F(RobustnessCliTest, BadValuesAreUsageErrors) {
  std::string err;
  EXPECT_EQ(Run("--rates 0,0.5 --out '" + Path("x") + "'", &err), 2);
  EXPECT_NE(err.find("--rates: 0.5 is not in [0, 0.5)"), std::string::npos) << err;
  EXPECT_EQ(Run("--types none,spike", &err), 2);
  EXPECT_NE(err.find("unknown name 'spike'"), std::string::npos) << err;
  EXPECT_EQ(Run("--datasets synthetic,mars", &err), 2);
  EXPECT_NE(err.find("'mars'"), std::string::npos) << err;
  EXPECT_EQ(Run("--rates 0,abc", &err), 2);
  EXPECT_EQ(Run("--methods LfD-GP,Nope", &err), 2);
  EXPECT_EQ(Run("--outlier-rates 0.1", &err), 2);
}

}  // namespace
}  // namespace levgp
