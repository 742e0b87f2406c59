// `levgp fit --method none` (the plain GP: leverages fixed at 1) against scikit-learn's plain GP,
// an independent implementation (tests/cli/sklearn_gp_predict.py generates the reference values),
// and its hyperparameter fit against the stationarity of the plain GP's likelihood.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

using Json = nlohmann::json;

int RunCommand(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class PlainGpOracleTest : public testing_support::TempDirTest {
 protected:
  PlainGpOracleTest() : TempDirTest("levgp_plain_gp") {}

  void SetUp() override {
    if (RunCommand(std::string(LEVGP_PYTHON) + " -c 'import sklearn' >/dev/null 2>&1") != 0) {
      GTEST_SKIP() << LEVGP_PYTHON << " cannot import sklearn";
    }
    TempDirTest::SetUp();
  }

  // A smooth 2-D field of n (odd) samples, every seventh reading a gross outlier, shifted so that
  // the upper median of y is 0 (then levgp's centring is the identity and `levgp evaluate`, which
  // does not centre, sees the data the fit saw). Columns x1, x2, y.
  std::string WriteField(int n) {
    std::mt19937_64 rng(17);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::normal_distribution<double> normal(0.0, 1.0);
    Eigen::MatrixXd values(n, 3);
    for (int i = 0; i < n; ++i) {
      values(i, 0) = unit(rng);
      values(i, 1) = unit(rng);
      values(i, 2) = std::sin(3.0 * values(i, 0)) * std::cos(2.0 * values(i, 1)) +
                     0.05 * normal(rng) + (i % 7 == 2 ? 2.5 : 0.0);
    }
    std::vector<double> sorted(values.col(2).data(), values.col(2).data() + n);
    std::sort(sorted.begin(), sorted.end());
    values.col(2).array() -= sorted[n / 2];
    const std::string path = Path("train.csv");
    std::string error;
    EXPECT_TRUE(WriteCsv(path, {"x1", "x2", "y"}, values, &error)) << error;
    return path;
  }

  std::string WriteTestInputs(int n) {
    Eigen::MatrixXd values(n, 2);
    for (int i = 0; i < n; ++i) {
      values(i, 0) = -0.1 + 1.2 * i / (n - 1.0);
      values(i, 1) = 0.5 + 0.4 * std::sin(7.0 * i);
    }
    const std::string path = Path("test.csv");
    std::string error;
    EXPECT_TRUE(WriteCsv(path, {"x1", "x2"}, values, &error)) << error;
    return path;
  }

  std::string Cli() const { return std::string("'") + LEVGP_CLI_PATH + "'"; }
};

// With fixed hyperparameters the plain GP has one answer: levgp's (all leverages 1) must be
// scikit-learn's to rounding, mean and latent variance. The default robust fit of the same data
// flags the outliers and so must differ from it: the comparison sees the leverages.
TEST_F(PlainGpOracleTest, MethodNonePredictsAsScikitLearnsPlainGp) {
  const std::string train = WriteField(61);
  const std::string test = WriteTestInputs(25);
  const std::string hyper = "g2=0.8,l2=0.09,w2=0.02";
  const std::string common = " --data '" + train + "' --inputs x1,x2 --outputs y --kernel se" +
                             " --hyper " + hyper + " --quiet";
  ASSERT_EQ(RunCommand(Cli() + " fit" + common + " --method none --model '" + Path("plain.json") +
                       "' --report '" + Path("plain_report.json") + "'"),
            0);
  ASSERT_EQ(RunCommand(Cli() + " fit" + common + " --model '" + Path("robust.json") + "'"), 0);
  for (const char* model : {"plain", "robust"}) {
    ASSERT_EQ(
        RunCommand(Cli() + " predict --model '" + Path(std::string(model) + ".json") +
                   "' --data '" + test + "' --out '" + Path(std::string(model) + ".csv") + "'"),
        0);
  }
  const Json report = Json::parse(ReadText(Path("plain_report.json")));
  EXPECT_EQ(report["method"], "none");
  for (double g : report["leverage"].get<std::vector<double>>()) EXPECT_EQ(g, 1.0);

  ASSERT_EQ(RunCommand(std::string(LEVGP_PYTHON) + " '" + LEVGP_SOURCE_DIR +
                       "/tests/cli/sklearn_gp_predict.py' '" + train + "' '" + test +
                       "' 0.8 0.09 0.02 se > '" + Path("oracle.txt") + "'"),
            0);
  std::istringstream oracle(ReadText(Path("oracle.txt")));
  Table plain, robust;
  std::string error;
  ASSERT_TRUE(ReadCsv(Path("plain.csv"), &plain, &error)) << error;
  ASSERT_TRUE(ReadCsv(Path("robust.csv"), &robust, &error)) << error;
  const int mean = plain.ColumnIndex("y_mean"), var = plain.ColumnIndex("y_var");
  double robust_gap = 0.0;
  for (int r = 0; r < plain.num_rows(); ++r) {
    double sklearn_mean = 0.0, sklearn_var = 0.0;
    ASSERT_TRUE(oracle >> sklearn_mean >> sklearn_var) << "row " << r;
    EXPECT_NEAR(plain.values(r, mean), sklearn_mean, 1e-9) << "row " << r;
    EXPECT_NEAR(plain.values(r, var), sklearn_var, 1e-9) << "row " << r;
    robust_gap = std::max(robust_gap, std::abs(robust.values(r, mean) - sklearn_mean));
  }
  EXPECT_GT(robust_gap, 0.05) << "the robust fit should differ from the plain GP here";
}

// Without --hyper, `--method none` fits the kernel by maximum likelihood of the plain GP on all
// samples: the fitted hyperparameters are a stationary point of L(g = 1) (by `levgp evaluate`,
// itself checked against scikit-learn). The default robust start trims the outliers first, so
// its kernel is not; and no sample is flagged.
TEST_F(PlainGpOracleTest, MethodNoneFitsThePlainLikelihood) {
  const std::string train = WriteField(61);
  auto fitted_gradient = [&](const std::string& method_flag, Json* fit_report) {
    const std::string report = Path("fit_report.json");
    EXPECT_EQ(RunCommand(Cli() + " fit --data '" + train +
                         "' --inputs x1,x2 --outputs y --kernel se --quiet" + method_flag +
                         " --model '" + Path("m.json") + "' --report '" + report + "'"),
              0);
    *fit_report = Json::parse(ReadText(report));
    const Json& h = (*fit_report)["hyper"];
    std::ostringstream spec;
    spec.precision(17);
    spec << "g2=" << h["g2"].get<double>() << ",l2=" << h["l2"].get<double>()
         << ",w2=" << h["w2"].get<double>();
    const std::string evaluate = Path("evaluate.json");
    EXPECT_EQ(RunCommand(Cli() + " evaluate --data '" + train +
                         "' --inputs x1,x2 --outputs y --kernel se --hyper " + spec.str() +
                         " --report '" + evaluate + "'"),
              0);
    // {"g2": dL/dlog g2, "l2": ..., "w2": ...}
    const Json gradient = Json::parse(ReadText(evaluate))["gradient"]["log_hyper"];
    EXPECT_EQ(gradient.size(), 3u);
    double norm = 0.0;
    for (const auto& item : gradient.items())
      norm = std::max(norm, std::abs(item.value().get<double>()));
    return norm;
  };
  Json plain_report, robust_report;
  const double plain_gradient = fitted_gradient(" --method none", &plain_report);
  const double robust_gradient = fitted_gradient("", &robust_report);
  EXPECT_LT(plain_gradient, 1e-2) << "max |dL/dlog theta| at the plain fit's kernel";
  EXPECT_GT(robust_gradient, 1.0) << "the robust start's kernel is not the plain maximum";
  EXPECT_TRUE(plain_report["outliers"].empty());
  EXPECT_FALSE(robust_report["outliers"].empty());
}

}  // namespace
}  // namespace levgp
