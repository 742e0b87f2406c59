// The linear prior mean (LeveragedGP::Options::mean = kLinear): a plane fitted by least absolute
// deviations, which gross errors do not tilt, and which predictions far from the data follow.
#include <gtest/gtest.h>

#include <Eigen/QR>
#include <cmath>
#include <memory>
#include <random>
#include <string>

#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"
#include "model/linear_trend.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

// n points of [0, 100]^2 (metres), y = 40 + 0.3 x1 - 0.2 x2 + a smooth bump + noise, and every
// fifth sample shifted up by 30-60 (gross errors, all one way: they pull a least-squares plane).
struct Field {
  Eigen::MatrixXd x, y;
};

Field PlaneField(int n, unsigned seed, bool errors) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 100.0), shift(30.0, 60.0);
  std::normal_distribution<double> noise(0.0, 0.3);
  Field f{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, 1)};
  for (int i = 0; i < n; ++i) {
    f.x(i, 0) = u(engine);
    f.x(i, 1) = u(engine);
    f.y(i, 0) = 40.0 + 0.3 * f.x(i, 0) - 0.2 * f.x(i, 1) +
                2.0 * std::sin(f.x(i, 0) / 15.0) * std::cos(f.x(i, 1) / 20.0) + noise(engine);
    if (errors && i % 5 == 2 && f.x(i, 0) > 50.0) f.y(i, 0) += shift(engine);
  }
  return f;
}

TEST(LinearTrendTest, GrossErrorsDoNotTiltTheLeastAbsolutePlane) {
  const Field f = PlaneField(2000, 3, /*errors=*/true);
  const Eigen::MatrixXd plane = internal::LeastAbsolutePlane(f.x, f.y);
  ASSERT_EQ(plane.rows(), 3);
  EXPECT_NEAR(plane(0, 0), 40.0, 1.0);
  EXPECT_NEAR(plane(1, 0), 0.3, 0.02);
  EXPECT_NEAR(plane(2, 0), -0.2, 0.02);
  // The same data by least squares: the errors on the right half tilt the x1 slope.
  Eigen::MatrixXd design(f.x.rows(), 3);
  design << Eigen::VectorXd::Ones(f.x.rows()), f.x;
  const Eigen::VectorXd squares = design.colPivHouseholderQr().solve(f.y.col(0));
  EXPECT_GT(std::abs(squares[1] - 0.3), 0.1);
}

TEST(LinearTrendTest, AnExactPlaneIsRecoveredInLargeCoordinates) {
  // Inputs in metres far from the origin (UTM-like): the scaling keeps the solve exact.
  Eigen::MatrixXd x(50, 2), y(50, 2);
  for (int i = 0; i < 50; ++i) {
    x(i, 0) = 4.5e5 + 37.0 * i;
    x(i, 1) = 5.2e6 + 11.0 * ((i * 7) % 50);
    y(i, 0) = 3.0 + 1e-3 * (x(i, 0) - 4.5e5) + 2e-3 * (x(i, 1) - 5.2e6);
    y(i, 1) = -1.0;
  }
  const Eigen::MatrixXd plane = internal::LeastAbsolutePlane(x, y);
  const Eigen::MatrixXd fitted = (x * plane.bottomRows(2)).rowwise() + plane.row(0);
  EXPECT_LT((fitted - y).cwiseAbs().maxCoeff(), 1e-6);
}

class LinearMeanTest : public testing_support::TempDirTest {
 protected:
  LinearMeanTest() : TempDirTest("levgp_linear_mean") {}
};

TEST_F(LinearMeanTest, PredictionsFarFromTheDataFollowThePlaneAndTheModelFileKeepsIt) {
  const Field f = PlaneField(300, 5, /*errors=*/false);
  const Kernel kernel = Kernel::SquaredExponential(4.0, 200.0, 0.09);
  Eigen::MatrixXd far(2, 2);
  far << 300.0, 50.0, -200.0, 50.0;  // the plane: 120 and -30
  for (const std::string solver : {"dense", "vecchia"}) {
    LeveragedGP::Options options;
    options.hyperparameters.fit = false;
    FromString(solver, &options.likelihood.solver);
    options.model.mean = MeanFunction::kLinear;
    LeveragedGP linear(kernel, options);
    options.model.mean = MeanFunction::kConstant;
    LeveragedGP constant(kernel, options);
    LeveragedGP::Summary summary;
    ASSERT_TRUE(linear.Fit(f.x, f.y, &summary)) << summary.message;
    ASSERT_TRUE(constant.Fit(f.x, f.y, &summary)) << summary.message;
    Prediction p, q;
    std::string error;
    ASSERT_TRUE(linear.Predict(far, &p, &error)) << error;
    ASSERT_TRUE(constant.Predict(far, &q, &error)) << error;
    EXPECT_NEAR(p.mean(0, 0), 40.0 + 0.3 * 300.0 - 10.0, 3.0) << solver;
    EXPECT_NEAR(p.mean(1, 0), 40.0 - 60.0 - 10.0, 3.0) << solver;
    // The constant mean reverts to the median (about 40 + 15 - 10).
    EXPECT_GT(std::abs(q.mean(0, 0) - p.mean(0, 0)), 40.0) << solver;
    // Inside the data both interpolate it.
    Prediction inside_linear, inside_constant;
    ASSERT_TRUE(linear.Predict(f.x.topRows(20), &inside_linear, &error)) << error;
    ASSERT_TRUE(constant.Predict(f.x.topRows(20), &inside_constant, &error)) << error;
    EXPECT_LT((inside_linear.mean - f.y.topRows(20)).cwiseAbs().maxCoeff(), 1.5) << solver;

    const std::string path = Path(solver + ".json");
    ASSERT_TRUE(SaveModel(linear, ModelMetadata(), path, &error)) << error;
    EXPECT_NE(ReadText(path).find("\"mean\": \"linear\""), std::string::npos);
    std::unique_ptr<LeveragedGP> loaded;
    ModelMetadata meta;
    ASSERT_TRUE(LoadModel(path, &loaded, &meta, &error)) << error;
    EXPECT_EQ(loaded->options().model.mean, MeanFunction::kLinear);
    Prediction r;
    ASSERT_TRUE(loaded->Predict(far, &r, &error)) << error;
    EXPECT_TRUE(r.mean == p.mean) << solver;
    // A constant-mean file says nothing of the mean: it reads as files before the option did.
    ASSERT_TRUE(SaveModel(constant, ModelMetadata(), Path("c.json"), &error)) << error;
    EXPECT_EQ(ReadText(Path("c.json")).find("\"mean\""), std::string::npos);
  }
}

}  // namespace
}  // namespace levgp
