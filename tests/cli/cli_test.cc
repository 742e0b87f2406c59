// End-to-end tests of the levgp executable: exit codes, messages, reports and output files.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "levgp/version.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

using Json = nlohmann::json;

struct RunResult {
  int code = -1;
  std::string out;
  std::string err;
};

class CliTest : public testing_support::TempDirTest {
 protected:
  CliTest() : TempDirTest("levgp_cli") {}

  static bool Exists(const std::string& path) { return std::ifstream(path).good(); }

  RunResult Run(const std::string& args) {
    RunResult result;
    const std::string out = Path("stdout.txt");
    const std::string err = Path("stderr.txt");
    const std::string command =
        std::string("'") + LEVGP_CLI_PATH + "' " + args + " >'" + out + "' 2>'" + err + "'";
    const int status = std::system(command.c_str());
    result.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    result.out = ReadText(out);
    result.err = ReadText(err);
    std::remove(out.c_str());
    std::remove(err.c_str());
    return result;
  }

  // A smooth 2-input, 2-output data set with a few gross outliers; columns x1, x2, y, y2, g, demo.
  std::string WriteData(const std::string& name, int n, unsigned seed = 5) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::normal_distribution<double> normal(0.0, 1.0);
    Eigen::MatrixXd values(n, 6);
    for (int i = 0; i < n; ++i) {
      const double x1 = unit(rng), x2 = unit(rng);
      values(i, 0) = x1;
      values(i, 1) = x2;
      values(i, 2) = std::sin(4.0 * x1) * std::cos(3.0 * x2) + 0.05 * normal(rng);
      values(i, 3) = x1 - x2 + 0.05 * normal(rng);
      values(i, 4) = 1.0;
      values(i, 5) = i % 4;
      if (i % 10 == 3) values(i, 2) += 3.0;
    }
    const std::string path = Path(name);
    std::string error;
    EXPECT_TRUE(WriteCsv(path, {"x1", "x2", "y", "y2", "g", "demo"}, values, &error)) << error;
    return path;
  }

  // Expects exit 2 and an error on stderr that starts with "levgp: error: " and holds `fragment`.
  void ExpectUsageError(const std::string& args, const std::string& fragment) {
    const RunResult result = Run(args);
    EXPECT_EQ(result.code, 2) << args << "\nstderr: " << result.err;
    EXPECT_EQ(result.err.rfind("levgp: error: ", 0), 0u) << result.err;
    EXPECT_NE(result.err.find(fragment), std::string::npos)
        << "stderr: " << result.err << "\nexpected: " << fragment;
  }

  std::string EvaluateArgs(const std::string& data, const std::string& extra = "") {
    return "evaluate --data '" + data + "' --inputs x1,x2 --outputs y --kernel se " +
           "--hyper g2=1,l2=0.1,w2=0.01 --report '" + Path("report.json") + "' " + extra;
  }
};

TEST_F(CliTest, UnknownFlagAndMissingCommand) {
  ExpectUsageError("evaluate --bogus 3", "--bogus");
  ExpectUsageError("", "subcommand");
  ExpectUsageError("frobnicate", "frobnicate");
  ExpectUsageError("evaluate --inputs x1 --outputs y --hyper g2=1,l2=1,w2=1 --report r.json",
                   "--data");
  ExpectUsageError(
      "evaluate --data d.csv --inputs x1 --outputs y --kernel matern "
      "--hyper g2=1,l2=1,w2=1 --report r.json",
      "--kernel");
}

// The navigation experiment's taper: refused elsewhere, and below one neighbour, before any run.
TEST_F(CliTest, ExperimentTaperIsCheckedBeforeAnyRun) {
  ExpectUsageError("experiment field --runs 1 --taper-neighbours 100", "--taper-neighbours");
  const std::string out = Path("taper_out");
  const RunResult result =
      Run("experiment navigation --runs 1 --n 50 --outlier-rates 0 "
          "--methods LfD-kNN --quiet --taper-neighbours 0.5 --out '" +
          out + "'");
  EXPECT_NE(result.code, 0);
  EXPECT_NE(result.err.find("taper_neighbours"), std::string::npos) << result.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST_F(CliTest, HelpExitsZero) {
  const RunResult result = Run("--help");
  EXPECT_EQ(result.code, 0);
  EXPECT_NE(result.out.find("evaluate"), std::string::npos);
  EXPECT_EQ(Run("fit --help").code, 0);
}

// One version everywhere: the command line says the library's (the Python package's is checked
// against both by ctest python_pip_install).
TEST_F(CliTest, VersionIsTheLibrarys) {
  const RunResult result = Run("--version");
  EXPECT_EQ(result.code, 0);
  EXPECT_EQ(result.out, std::string(Version()) + "\n");
}

TEST_F(CliTest, BadCsvNamesFileLineColumn) {
  const std::string ragged = WriteText("ragged.csv", "x1,x2,y\n1,2,3\n4,5\n");
  ExpectUsageError(EvaluateArgs(ragged), ragged + ":3:3: ragged row");
  const std::string word = WriteText("word.csv", "x1,x2,y\n1,2,3\n4,five,6\n");
  ExpectUsageError(EvaluateArgs(word), word + ":3:2: not a number: 'five'");
  const std::string nan = WriteText("nan.csv", "x1,x2,y\n1,2,NaN\n");
  ExpectUsageError(EvaluateArgs(nan), nan + ":2:3: non-finite value");
  const std::string inf = WriteText("inf.csv", "x1,x2,y\n1,2,3\n4,5,6\n-inf,1,1\n");
  ExpectUsageError(EvaluateArgs(inf), inf + ":4:1: non-finite value");
  const std::string empty = WriteText("empty.csv", "");
  ExpectUsageError(EvaluateArgs(empty), empty + ":1:1: empty file");
  const std::string header_only = WriteText("header.csv", "x1,x2,y\n");
  ExpectUsageError(EvaluateArgs(header_only), header_only + ":2:1: no data rows");
  const std::string no_header = WriteText("noheader.csv", "1,2,3\n4,5,6\n");
  ExpectUsageError(EvaluateArgs(no_header), no_header + ":1:1: missing header");
  const std::string duplicate = WriteText("dup.csv", "x1,x2,x1\n1,2,3\n");
  ExpectUsageError(EvaluateArgs(duplicate), duplicate + ":1:3: duplicate column name 'x1'");
  ExpectUsageError(EvaluateArgs(Path("absent.csv")), "absent.csv: cannot open");
  EXPECT_FALSE(Exists(Path("report.json")));
}

TEST_F(CliTest, MissingColumn) {
  const std::string data = WriteText("d.csv", "x1,x2,y\n1,2,3\n");
  ExpectUsageError("evaluate --data '" + data +
                       "' --inputs x1,x3 --outputs y --hyper g2=1,l2=1,w2=1 --report '" +
                       Path("r.json") + "'",
                   data + ": no column 'x3' (columns: x1, x2, y)");
  ExpectUsageError("evaluate --data '" + data +
                       "' --inputs x1,,x2 --outputs y --hyper g2=1,l2=1,w2=1 --report '" +
                       Path("r.json") + "'",
                   "--inputs: empty column name");
}

TEST_F(CliTest, BadHyperSpecNamesKeyOrValue) {
  const std::string data = WriteData("d.csv", 10);
  const std::string base = "evaluate --data '" + data + "' --inputs x1,x2 --outputs y --report '" +
                           Path("r.json") + "' ";
  ExpectUsageError(base + "--hyper g2=1,l3=0.1,w2=0.01", "unknown key 'l3'");
  ExpectUsageError(base + "--hyper g2=1,l2=abc,w2=0.01", "bad value 'abc' for 'l2'");
  ExpectUsageError(base + "--hyper g2=1,l2=-0.1,w2=0.01", "bad value '-0.1' for 'l2'");
  ExpectUsageError(base + "--hyper g2=1,l2=0.1", "missing 'w2'");
  ExpectUsageError(base + "--hyper g2=1,l2=0.1,w2", "'w2' is not KEY=VALUE");
  ExpectUsageError(base + "--kernel wendland --hyper g2=1,l2=0.1,w2=0.01", "unknown key 'l2'");
  ExpectUsageError(base + "--kernel wendland --hyper g2=1,radius=0.5,w2=0.01,smoothness=7",
                   "bad value '7' for 'smoothness'");
}

TEST_F(CliTest, LeverageOutsideRangeNamesPlace) {
  const std::string data = WriteText("lev.csv", "x,y,g\n0,1,1\n1,2,-0.5\n2,3,1.5\n");
  ExpectUsageError("evaluate --data '" + data +
                       "' --inputs x --outputs y --hyper g2=1,l2=1,w2=0.1 --leverage-column g "
                       "--report '" +
                       Path("r.json") + "'",
                   data + ":4:3: leverage 1.5");
}

TEST_F(CliTest, EvaluateReportHasRequiredKeysAndLengths) {
  const int n = 30;
  const std::string data = WriteData("d.csv", n);
  const RunResult result = Run(EvaluateArgs(data, "--leverage-column g"));
  ASSERT_EQ(result.code, 0) << result.err;
  const Json report = Json::parse(ReadText(Path("report.json")));
  ASSERT_TRUE(report.contains("log_marginal_likelihood"));
  EXPECT_TRUE(report["log_marginal_likelihood"].is_number());
  EXPECT_EQ(report["n"], n);
  EXPECT_EQ(report["solver"], "dense");
  EXPECT_TRUE(report["seconds"].is_number());
  ASSERT_EQ(report["gradient"]["leverage"].size(), static_cast<size_t>(n));
  for (const char* key : {"g2", "l2", "w2"}) {
    EXPECT_TRUE(report["gradient"]["log_hyper"][key].is_number()) << key;
  }
  EXPECT_FALSE(report["gradient"].contains("leverage_stderr"));
  EXPECT_EQ(ListDir(dir_), (std::vector<std::string>{"d.csv", "report.json"}));
}

TEST_F(CliTest, StochasticEvaluateReportsStandardErrors) {
  const int n = 25;
  const std::string data = WriteData("d.csv", n);
  const RunResult result = Run(EvaluateArgs(data, "--gradient stochastic --probes 16 --seed 3"));
  ASSERT_EQ(result.code, 0) << result.err;
  const Json report = Json::parse(ReadText(Path("report.json")));
  EXPECT_EQ(report["gradient"]["leverage_stderr"].size(), static_cast<size_t>(n));
  for (const char* key : {"g2", "l2", "w2"}) {
    EXPECT_TRUE(report["gradient"]["log_hyper_stderr"][key].is_number()) << key;
  }
}

TEST_F(CliTest, WendlandEvaluateKeysRadius) {
  const std::string data = WriteData("d.csv", 20);
  const RunResult result =
      Run("evaluate --data '" + data + "' --inputs x1,x2 --outputs y,y2 --kernel wendland " +
          "--hyper g2=1,radius=0.6,w2=0.01,smoothness=2 --solver dense --report '" +
          Path("report.json") + "'");
  ASSERT_EQ(result.code, 0) << result.err;
  const Json report = Json::parse(ReadText(Path("report.json")));
  for (const char* key : {"g2", "radius", "w2"}) {
    EXPECT_TRUE(report["gradient"]["log_hyper"][key].is_number()) << key;
  }
  EXPECT_FALSE(report["gradient"]["log_hyper"].contains("l2"));
}

TEST_F(CliTest, SingleSampleWorks) {
  const std::string data = WriteText("one.csv", "x1,x2,y\n0.5,0.25,1.5\n");
  const RunResult evaluate = Run(EvaluateArgs(data));
  ASSERT_EQ(evaluate.code, 0) << evaluate.err;
  const Json report = Json::parse(ReadText(Path("report.json")));
  EXPECT_EQ(report["n"], 1);
  EXPECT_EQ(report["gradient"]["leverage"].size(), 1u);
  // L = -y^2 / (2 (g2 + w2)) - log(2 pi (g2 + w2)) / 2 for one sample.
  const double variance = 1.0 + 0.01;
  const double expected =
      -1.5 * 1.5 / (2.0 * variance) - 0.5 * std::log(2.0 * 3.14159265358979323846 * variance);
  EXPECT_NEAR(report["log_marginal_likelihood"].get<double>(), expected, 1e-12);

  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 --model '" +
                            Path("m.json") + "' --quiet");
  ASSERT_EQ(fit.code, 0) << fit.err;
  const RunResult predict = Run("predict --model '" + Path("m.json") + "' --data '" + data +
                                "' --out '" + Path("p.csv") + "'");
  ASSERT_EQ(predict.code, 0) << predict.err;
}

TEST_F(CliTest, DuplicateInputsWork) {
  // Repeated rows (the same input twice, different outputs) and a repeated input column.
  const std::string data =
      WriteText("dup.csv", "x1,x2,y\n0.1,0.2,1\n0.1,0.2,1.2\n0.5,0.5,0\n0.1,0.2,0.9\n0.9,0.1,-1\n");
  const RunResult rows = Run(EvaluateArgs(data));
  ASSERT_EQ(rows.code, 0) << rows.err;
  const RunResult columns =
      Run("evaluate --data '" + data + "' --inputs x1,x1,x2 --outputs y " +
          "--hyper g2=1,l2=0.1,w2=0.01 --report '" + Path("report2.json") + "'");
  ASSERT_EQ(columns.code, 0) << columns.err;
  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 --model '" +
                            Path("m.json") + "' --quiet");
  EXPECT_EQ(fit.code, 0) << fit.err;
}

TEST_F(CliTest, FitThenPredictRoundTrip) {
  const int n = 40;
  const std::string data = WriteData("d.csv", n);
  const RunResult fit =
      Run("fit --data '" + data + "' --inputs x1,x2 --outputs y,y2 --kernel se " +
          "--hyper g2=1,l2=0.1,w2=0.01 --regularizer l1 --lambda 1 --max-iterations 100 " +
          "--seed 2 --model '" + Path("model.json") + "' --report '" + Path("fit.json") + "'");
  ASSERT_EQ(fit.code, 0) << fit.err;
  ASSERT_TRUE(Exists(Path("model.json")));
  const Json report = Json::parse(ReadText(Path("fit.json")));
  for (const char* key : {"leverage", "iterations", "objective", "log_marginal_likelihood",
                          "sparsity", "seconds", "termination", "hyper", "outliers"}) {
    EXPECT_TRUE(report.contains(key)) << key;
  }
  ASSERT_EQ(report["leverage"].size(), static_cast<size_t>(n));
  for (const Json& index : report["outliers"]) {
    EXPECT_LT(report["leverage"][index.get<int>()].get<double>(), 0.5);
  }
  EXPECT_TRUE(report["hyper"]["l2"].is_number());
  EXPECT_FALSE(fit.err.empty());  // The brief report.

  const std::string test = WriteText("t.csv", "x2,x1,other\n0.5,0.5,7\n0.1,0.9,8\n0.3,0.3,9\n");
  const RunResult predict = Run("predict --model '" + Path("model.json") + "' --data '" + test +
                                "' --out '" + Path("p.csv") + "'");
  ASSERT_EQ(predict.code, 0) << predict.err;
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(Path("p.csv"), &table, &error)) << error;
  EXPECT_EQ(table.columns, (std::vector<std::string>{"y_mean", "y_var", "y_noisy_var", "y2_mean",
                                                     "y2_var", "y2_noisy_var"}));
  ASSERT_EQ(table.num_rows(), 3);
  // One correlation, each output its own scale: the variances of y2 are those of y times one
  // factor, s^2.
  for (int r = 0; r < 3; ++r) {
    EXPECT_GE(table.values(r, 1), 0.0);
    EXPECT_GT(table.values(r, 2), table.values(r, 1));
    EXPECT_NEAR(table.values(r, 4) / table.values(r, 1), table.values(0, 4) / table.values(0, 1),
                1e-9);
  }
  // --mean-only: the mean columns alone, the same values.
  const RunResult mean_only = Run("predict --mean-only --model '" + Path("model.json") +
                                  "' --data '" + test + "' --out '" + Path("pm.csv") + "'");
  ASSERT_EQ(mean_only.code, 0) << mean_only.err;
  Table means;
  ASSERT_TRUE(ReadCsv(Path("pm.csv"), &means, &error)) << error;
  EXPECT_EQ(means.columns, (std::vector<std::string>{"y_mean", "y2_mean"}));
  ASSERT_EQ(means.num_rows(), 3);
  for (int r = 0; r < 3; ++r) {
    EXPECT_EQ(means.values(r, 0), table.values(r, 0));
    EXPECT_EQ(means.values(r, 1), table.values(r, 3));
  }

  // A test file without the model's input columns is refused by name.
  const std::string wrong = WriteText("wrong.csv", "a,b\n1,2\n");
  ExpectUsageError("predict --model '" + Path("model.json") + "' --data '" + wrong + "' --out '" +
                       Path("p2.csv") + "'",
                   "no column 'x1'");
  const std::string corrupt = WriteText("corrupt.json", "{\"format\": \"levgp-model\", ");
  ExpectUsageError(
      "predict --model '" + corrupt + "' --data '" + test + "' --out '" + Path("p3.csv") + "'",
      "corrupt or truncated JSON at byte");
  EXPECT_FALSE(Exists(Path("p2.csv")));
  EXPECT_FALSE(Exists(Path("p3.csv")));
}

// The full-scale solver through the CLI: the report names it, the model file keeps its options,
// and predict rebuilds it (mean-only and with variances give the same means).
TEST_F(CliTest, FullScaleSolverRoundTripsThroughTheModelFile) {
  const std::string data = WriteData("d.csv", 400);
  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --solver full-scale "
                            "--kernel se --inducing 60 --taper-neighbours 25 --model '" +
                            Path("model.json") + "' --report '" + Path("fit.json") + "' --quiet");
  ASSERT_EQ(fit.code, 0) << fit.err;
  const Json report = Json::parse(ReadText(Path("fit.json")));
  EXPECT_EQ(report["solver"], "full-scale");
  EXPECT_EQ(report["kernel"], "se");
  const Json model = Json::parse(ReadText(Path("model.json")));
  EXPECT_EQ(model["likelihood"]["solver"], "full-scale");
  EXPECT_EQ(model["likelihood"]["inducing_points"], 60);
  const std::string test = WriteText("t.csv", "x1,x2\n0.1,0.2\n0.5,0.5\n0.9,0.3\n");
  const RunResult full = Run("predict --model '" + Path("model.json") + "' --data '" + test +
                             "' --out '" + Path("p.csv") + "'");
  ASSERT_EQ(full.code, 0) << full.err;
  const RunResult mean_only = Run("predict --mean-only --model '" + Path("model.json") +
                                  "' --data '" + test + "' --out '" + Path("pm.csv") + "'");
  ASSERT_EQ(mean_only.code, 0) << mean_only.err;
  Table table, means;
  std::string error;
  ASSERT_TRUE(ReadCsv(Path("p.csv"), &table, &error)) << error;
  ASSERT_TRUE(ReadCsv(Path("pm.csv"), &means, &error)) << error;
  for (int r = 0; r < 3; ++r) {
    EXPECT_EQ(means.values(r, 0), table.values(r, 0));
    EXPECT_GT(table.values(r, 1), 0.0);
  }
  ExpectUsageError("fit --data '" + data +
                       "' --inputs x1,x2 --outputs y --solver lowrank --model '" + Path("m2.json") +
                       "'",
                   "--solver");
}

TEST_F(CliTest, FitWithoutHyperStartsFromInitialKernel) {
  const std::string data = WriteData("d.csv", 30);
  const RunResult fit =
      Run("fit --data '" + data + "' --inputs x1,x2 --outputs y --max-iterations 30 --model '" +
          Path("model.json") + "' --report '" + Path("fit.json") + "' --quiet");
  ASSERT_EQ(fit.code, 0) << fit.err;
  const Json report = Json::parse(ReadText(Path("fit.json")));
  EXPECT_EQ(report["fit_hyper"], true);
}

// --kernel auto (the default): se at any size (dense, then full-scale), wendland when --hyper names
// a radius or --solver is cholmod.
TEST_F(CliTest, AutoKernelFollowsTheHyperKeysAndTheSolver) {
  const std::string few = WriteData("few.csv", 60);
  auto kernel_of = [this](const std::string& data, const std::string& extra) {
    const RunResult fit =
        Run("fit --data '" + data + "' --inputs x1,x2 --outputs y " + extra + " --model '" +
            Path("m.json") + "' --report '" + Path("r.json") + "' --quiet");
    EXPECT_EQ(fit.code, 0) << fit.err;
    return Json::parse(ReadText(Path("r.json")))["kernel"].get<std::string>();
  };
  EXPECT_EQ(kernel_of(few, "--hyper w2=0.01"), "se");
  // The sample count no longer switches the kernel (the solver follows it: FullScale.AutoPicks...).
  EXPECT_EQ(kernel_of(few, "--hyper w2=0.01 --solver cholmod"), "wendland");
  EXPECT_EQ(kernel_of(few, "--hyper g2=1,radius=0.5,w2=0.01"), "wendland");
}

// --kernel auto compares SE with the Matern kernels on the robust start's inliers: an
// Ornstein-Uhlenbeck path (the Matern 1/2 covariance) comes out rough, through the full-scale
// solver as well, and a named Matern kernel is kept as given.
TEST_F(CliTest, AutoKernelChoosesTheRoughKernelForARoughField) {
  const int n = 200;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd values(n, 2);
  double path = 0.0;
  for (int i = 0; i < n; ++i) {
    values(i, 0) = i / (n - 1.0);
    const double rho = std::exp(-1.0 / (n - 1.0) / 0.2);
    path = rho * path + std::sqrt(1.0 - rho * rho) * normal(rng);
    values(i, 1) = path + 0.05 * normal(rng);
  }
  std::string error;
  ASSERT_TRUE(WriteCsv(Path("ou.csv"), {"x", "y"}, values, &error)) << error;
  auto fit = [this](const std::string& extra) {
    const RunResult run =
        Run("fit --data '" + Path("ou.csv") + "' --inputs x --outputs y " + extra + " --model '" +
            Path("m.json") + "' --report '" + Path("r.json") + "' --quiet");
    EXPECT_EQ(run.code, 0) << run.err;
    return Json::parse(ReadText(Path("r.json")));
  };
  const Json automatic = fit("");
  EXPECT_EQ(automatic["kernel"], "matern12") << automatic["kernel_likelihoods"];
  EXPECT_EQ(automatic["kernel_likelihoods"].size(), 4u);
  EXPECT_EQ(Json::parse(ReadText(Path("m.json")))["kernel"]["type"], "matern");
  EXPECT_EQ(fit("--solver full-scale --inducing 40 --taper-neighbours 20")["kernel"], "matern12");
  const RunResult predict =
      Run("predict --model '" + Path("m.json") + "' --data '" +
          WriteText("t.csv", "x\n0.25\n0.5\n") + "' --out '" + Path("p.csv") + "'");
  EXPECT_EQ(predict.code, 0) << predict.err;
  const Json named = fit("--kernel matern52");
  EXPECT_EQ(named["kernel"], "matern52");
  EXPECT_TRUE(named["kernel_likelihoods"].empty());
  EXPECT_EQ(fit("--kernel matern32 --hyper g2=1,l2=0.04,w2=0.01")["hyper"]["l2"], 0.04);
  ExpectUsageError("fit --data '" + Path("ou.csv") + "' --inputs x --outputs y --kernel matern " +
                       "--model '" + Path("m2.json") + "'",
                   "--kernel");
}

TEST_F(CliTest, FitTiesLeveragesByColumn) {
  const std::string data = WriteData("d.csv", 24);
  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 "
                            "--tie-leverage-by demo --max-iterations 50 --model '" +
                            Path("model.json") + "' --report '" + Path("fit.json") + "' --quiet");
  ASSERT_EQ(fit.code, 0) << fit.err;
  const Json report = Json::parse(ReadText(Path("fit.json")));
  const Json& leverage = report["leverage"];
  ASSERT_EQ(leverage.size(), 24u);
  for (int i = 4; i < 24; ++i) EXPECT_EQ(leverage[i], leverage[i % 4]) << i;
  ExpectUsageError("fit --data '" + data +
                       "' --inputs x1,x2 --outputs y --tie-leverage-by nope --model '" +
                       Path("m2.json") + "'",
                   "no column 'nope'");
}

TEST_F(CliTest, FailingWriteLeavesNoFile) {
  const std::string data = WriteData("d.csv", 10);
  const std::string missing = Path("no_such_dir") + "/report.json";
  const RunResult evaluate = Run("evaluate --data '" + data +
                                 "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 "
                                 "--report '" +
                                 missing + "'");
  EXPECT_NE(evaluate.code, 0);
  EXPECT_NE(evaluate.err.find("no_such_dir"), std::string::npos) << evaluate.err;
  EXPECT_FALSE(Exists(missing));
  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 --model '" +
                            Path("m.json") + "' --report '" + missing + "' --quiet");
  EXPECT_NE(fit.code, 0);
  EXPECT_FALSE(Exists(Path("m.json")));
  EXPECT_EQ(ListDir(dir_), (std::vector<std::string>{"d.csv"}));
}

TEST_F(CliTest, OutputOverADirectoryFailsAtomically) {
  // The directory check passes, the final rename does not: the temporary must be cleaned up.
  const std::string data = WriteData("d.csv", 10);
  const std::string target = Path("occupied");
  ASSERT_EQ(std::system(("mkdir -p '" + target + "/inner'").c_str()), 0);
  const RunResult evaluate = Run("evaluate --data '" + data +
                                 "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 "
                                 "--report '" +
                                 target + "'");
  EXPECT_EQ(evaluate.code, 1) << evaluate.err;
  EXPECT_EQ(evaluate.err.rfind("levgp: error: ", 0), 0u) << evaluate.err;
  EXPECT_EQ(ListDir(dir_), (std::vector<std::string>{"d.csv", "occupied"}));
  for (const std::string& name : ListDir(dir_)) {
    EXPECT_EQ(name.find(".tmp."), std::string::npos) << name;
  }
}

TEST_F(CliTest, InvalidOptionsAreUsageErrors) {
  const std::string data = WriteData("d.csv", 10);
  ExpectUsageError("fit --data '" + data + "' --inputs x1,x2 --outputs y --lambda -1 --model '" +
                       Path("m.json") + "'",
                   "--lambda");
  ExpectUsageError("fit --data '" + data + "' --inputs x1,x2 --outputs y --start given --model '" +
                       Path("m.json") + "'",
                   "--leverage-column");
  ExpectUsageError(EvaluateArgs(data, "--probes 0"), "--probes");
}

// --method none is the plain GP: every leverage stays 1 where the default fit flags the outliers
// of the same data (WriteData shifts every tenth reading by 3).
TEST_F(CliTest, FitMethodNoneKeepsEveryLeverage) {
  const std::string data = WriteData("d.csv", 40);
  const std::string common =
      "fit --data '" + data + "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 --quiet";
  const RunResult plain = Run(common + " --method none --model '" + Path("plain.json") +
                              "' --report '" + Path("plain.json.report") + "'");
  ASSERT_EQ(plain.code, 0) << plain.err;
  const Json report = Json::parse(ReadText(Path("plain.json.report")));
  EXPECT_EQ(report["method"], "none");
  EXPECT_EQ(report["termination"], "plain GP");
  EXPECT_TRUE(report["outliers"].empty());
  for (double g : report["leverage"].get<std::vector<double>>()) EXPECT_EQ(g, 1.0);
  const RunResult robust = Run(common + " --model '" + Path("robust.json") + "' --report '" +
                               Path("robust.json.report") + "'");
  ASSERT_EQ(robust.code, 0) << robust.err;
  EXPECT_FALSE(Json::parse(ReadText(Path("robust.json.report")))["outliers"].empty());
  const RunResult bad = Run(common + " --method plain --model '" + Path("m.json") + "'");
  EXPECT_NE(bad.code, 0);
  EXPECT_NE(bad.err.find("none"), std::string::npos) << bad.err;
}

// --plot draws the fit with the Python package next to the binary: a PNG (2-D field, and the
// trajectories kind with --tie-leverage-by), written by rename (no temporary left); without an
// interpreter it refuses before fitting, naming what is missing, and writes nothing.
TEST_F(CliTest, FitPlotWritesAPngOrRefusesBeforeFitting) {
  if (std::system(
          (std::string(LEVGP_PYTHON) + " -c 'import matplotlib' >/dev/null 2>&1").c_str()) != 0) {
    GTEST_SKIP() << LEVGP_PYTHON << " cannot import matplotlib";
  }
  const std::string data = WriteData("d.csv", 40);
  const std::string common =
      "fit --data '" + data + "' --inputs x1,x2 --outputs y --hyper g2=1,l2=0.1,w2=0.01 --quiet";
  if (!LEVGP_TEST_HAVE_PYTHON_PACKAGE) {
    // A build without the Python package (the sanitizer build) refuses before fitting.
    const RunResult refused =
        Run(common + " --model '" + Path("m0.json") + "' --plot '" + Path("m0.png") + "'");
    EXPECT_EQ(refused.code, 2) << refused.err;
    EXPECT_NE(refused.err.find("levgp Python package"), std::string::npos) << refused.err;
    EXPECT_FALSE(Exists(Path("m0.json")));
    EXPECT_FALSE(Exists(Path("m0.png")));
    return;
  }
  auto is_png = [](const std::string& path) {
    std::ifstream stream(path, std::ios::binary);
    char magic[8] = {};
    stream.read(magic, 8);
    return stream.good() && std::string(magic + 1, 3) == "PNG";
  };
  const RunResult field =
      Run(common + " --model '" + Path("m.json") + "' --plot '" + Path("field.png") + "'");
  ASSERT_EQ(field.code, 0) << field.err;
  EXPECT_TRUE(is_png(Path("field.png")));
  const RunResult trajectories = Run(common + " --tie-leverage-by demo --model '" +
                                     Path("m2.json") + "' --plot '" + Path("demos.png") + "'");
  ASSERT_EQ(trajectories.code, 0) << trajectories.err;
  EXPECT_TRUE(is_png(Path("demos.png")));
  for (const std::string& name : ListDir(dir_)) {
    EXPECT_EQ(name.find(".levgp-plot-"), std::string::npos) << name;
  }

  ::setenv("LEVGP_PYTHON", "/nonexistent/python3", 1);
  const RunResult missing =
      Run(common + " --model '" + Path("m3.json") + "' --plot '" + Path("m3.png") + "'");
  ::unsetenv("LEVGP_PYTHON");
  EXPECT_EQ(missing.code, 2) << missing.err;
  EXPECT_NE(missing.err.find("Python interpreter"), std::string::npos) << missing.err;
  EXPECT_FALSE(Exists(Path("m3.json")));
  EXPECT_FALSE(Exists(Path("m3.png")));
}

}  // namespace
}  // namespace levgp

namespace levgp {
namespace {

// --solver vecchia end to end: the fit flags the planted outliers, the model file names the
// solver and its neighbours, predict reloads it without a factorisation, and bad counts are
// refused before any work.
TEST_F(CliTest, VecchiaFitPredictRoundTrip) {
  const std::string data = WriteData("vecchia.csv", 1500);
  const std::string model = Path("vecchia_model.json");
  const RunResult fit = Run("fit --data '" + data +
                            "' --inputs x1,x2 --outputs y --solver vecchia --kernel matern32 "
                            "--neighbours 12 --prediction-neighbours 40 --model '" +
                            model + "' --report '" + Path("vecchia_report.json") + "'");
  ASSERT_EQ(fit.code, 0) << fit.err;
  std::ifstream file(model);
  const Json document = Json::parse(file);
  EXPECT_EQ(document["likelihood"]["solver"], "vecchia");
  EXPECT_EQ(document["likelihood"]["vecchia_neighbours"], 12);
  EXPECT_EQ(document["likelihood"]["prediction_neighbours"], 40);
  const std::vector<double> leverage = document["training"]["leverage"];
  int outliers_flagged = 0, clean_flagged = 0;
  for (int i = 0; i < 1500; ++i) {
    if (i % 10 == 3)
      outliers_flagged += leverage[i] == 0.0;
    else
      clean_flagged += leverage[i] == 0.0;
  }
  EXPECT_GE(outliers_flagged, 145);
  EXPECT_LE(clean_flagged, 14);
  const std::string out = Path("vecchia_pred.csv");
  const RunResult predict =
      Run("predict --model '" + model + "' --data '" + data + "' --out '" + out + "'");
  ASSERT_EQ(predict.code, 0) << predict.err;
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(out, &table, &error)) << error;
  ASSERT_EQ(table.num_rows(), 1500);
  const int mean = table.ColumnIndex("y_mean");
  ASSERT_GE(mean, 0);
  double square = 0.0;
  int clean = 0;
  Table input;
  ASSERT_TRUE(ReadCsv(data, &input, &error)) << error;
  for (int i = 0; i < 1500; ++i) {
    if (i % 10 == 3) continue;
    const double r = table.values(i, mean) - input.values(i, input.ColumnIndex("y"));
    square += r * r;
    ++clean;
  }
  // The noise sd is 0.05: the clean samples are predicted within a few noise sds.
  EXPECT_LT(std::sqrt(square / clean), 0.1);
  ExpectUsageError("fit --data '" + data +
                       "' --inputs x1,x2 --outputs y --solver vecchia "
                       "--neighbours 0 --model '" +
                       Path("m0.json") + "'",
                   "--neighbours");
  EXPECT_FALSE(Exists(Path("m0.json")));
}

}  // namespace
}  // namespace levgp

namespace levgp {
namespace {

// evaluate --solver vecchia conditioned on every earlier sample reports the dense likelihood and
// gradients; with few neighbours it reports its own approximation.
// Above 5,000 samples auto is the nearest-neighbour model for a global kernel, and the report
// says what that fit did.
TEST_F(CliTest, AutoAboveTheDenseRangeIsTheVecchiaModelAndReportsIt) {
  const std::string data = WriteData("auto_vecchia.csv", 5200);
  const RunResult fit =
      Run("fit --data '" + data + "' --inputs x1,x2 --outputs y --kernel matern32 " + "--model '" +
          Path("auto_model.json") + "' --report '" + Path("auto_report.json") + "' --quiet");
  ASSERT_EQ(fit.code, 0) << fit.err;
  const Json report = Json::parse(ReadText(Path("auto_report.json")));
  EXPECT_EQ(report["solver"], "vecchia");
  ASSERT_TRUE(report.contains("vecchia"));
  EXPECT_GE(report["vecchia"]["steps_flagged"].size(), 1u);
}

TEST_F(CliTest, EvaluateVecchiaWithEveryNeighbourIsTheDenseLikelihood) {
  const std::string data = WriteData("evaluate_vecchia.csv", 150);
  auto report = [&](const std::string& solver) {
    const RunResult result = Run(EvaluateArgs(data, "--solver " + solver));
    EXPECT_EQ(result.code, 0) << result.err;
    std::ifstream file(Path("report.json"));
    return Json::parse(file);
  };
  const Json dense = report("dense");
  const Json vecchia = report("vecchia --neighbours 200");
  const Json few = report("vecchia --neighbours 3");
  EXPECT_EQ(vecchia["solver"], "vecchia");
  const double l = dense["log_marginal_likelihood"];
  EXPECT_NEAR(vecchia["log_marginal_likelihood"].get<double>(), l, 1e-9 * std::abs(l));
  EXPECT_GT(std::abs(few["log_marginal_likelihood"].get<double>() - l), 1e-6);
  const std::vector<double> a = dense["gradient"]["leverage"], b = vecchia["gradient"]["leverage"];
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-7 * (1.0 + std::abs(a[i])));
  for (const char* name : {"g2", "l2", "w2"}) {
    const double g = dense["gradient"]["log_hyper"][name];
    EXPECT_NEAR(vecchia["gradient"]["log_hyper"][name].get<double>(), g,
                1e-7 * (1.0 + std::abs(g)));
  }
}

}  // namespace
}  // namespace levgp
