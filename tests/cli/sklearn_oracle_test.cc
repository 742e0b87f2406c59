// `levgp evaluate` (all leverages 1, SE and Matern kernels) against scikit-learn's log marginal
// likelihood, an independent implementation (tests/cli/sklearn_oracle.py is the generator of the
// reference values).
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>

#include "levgp/io/dataset_io.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

int RunCommand(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class SklearnOracleTest : public testing_support::TempDirTest {
 protected:
  SklearnOracleTest() : TempDirTest("levgp_oracle") {}

  void SetUp() override {
    if (RunCommand(std::string(LEVGP_PYTHON) + " -c 'import sklearn' >/dev/null 2>&1") != 0) {
      GTEST_SKIP() << LEVGP_PYTHON << " cannot import sklearn";
    }
    TempDirTest::SetUp();
  }
};

TEST_F(SklearnOracleTest, LogMarginalLikelihoodMatches) {
  const int n = 50;
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd values(n, 3);
  for (int i = 0; i < n; ++i) {
    values(i, 0) = unit(rng);
    values(i, 1) = unit(rng);
    // Not centred on purpose: sklearn with normalize_y=False uses a zero prior mean, as levgp does.
    values(i, 2) = 0.5 + std::sin(2.0 * values(i, 0)) * values(i, 1) + 0.1 * normal(rng);
  }
  const std::string data = dir_ + "/data.csv";
  std::string error;
  ASSERT_TRUE(WriteCsv(data, {"x1", "x2", "y"}, values, &error)) << error;

  struct Hyper {
    const char* kernel;
    const char* g2;
    const char* l2;
    const char* w2;
  };
  for (const Hyper& hyper :
       {Hyper{"se", "1", "0.25", "0.01"}, Hyper{"se", "2.5", "0.04", "0.001"},
        Hyper{"se", "0.3", "1.7", "0.2"}, Hyper{"matern12", "1", "0.25", "0.01"},
        Hyper{"matern32", "2.5", "0.04", "0.001"}, Hyper{"matern52", "0.3", "1.7", "0.2"},
        Hyper{"matern12", "0.7", "4", "0.05"}}) {
    SCOPED_TRACE(std::string(hyper.kernel) + " g2=" + hyper.g2 + " l2=" + hyper.l2 +
                 " w2=" + hyper.w2);
    const std::string report = dir_ + "/report.json";
    const std::string evaluate = std::string("'") + LEVGP_CLI_PATH + "' evaluate --data '" + data +
                                 "' --inputs x1,x2 --outputs y --kernel " + hyper.kernel +
                                 " --hyper g2=" + hyper.g2 + ",l2=" + hyper.l2 + ",w2=" + hyper.w2 +
                                 " --report '" + report + "'";
    ASSERT_EQ(RunCommand(evaluate), 0) << evaluate;
    const double levgp_value =
        nlohmann::json::parse(ReadText(report))["log_marginal_likelihood"].get<double>();

    const std::string oracle_out = dir_ + "/oracle.txt";
    const std::string oracle = std::string(LEVGP_PYTHON) + " '" + LEVGP_SOURCE_DIR +
                               "/tests/cli/sklearn_oracle.py' '" + data + "' " + hyper.g2 + " " +
                               hyper.l2 + " " + hyper.w2 + " " + hyper.kernel + " > '" +
                               oracle_out + "'";
    ASSERT_EQ(RunCommand(oracle), 0) << oracle;
    const double sklearn_value = std::stod(ReadText(oracle_out));
    EXPECT_NEAR(levgp_value, sklearn_value, 1e-8 * std::abs(sklearn_value))
        << "levgp " << levgp_value << " sklearn " << sklearn_value;
  }
}

}  // namespace
}  // namespace levgp
