#include "levgp/likelihood/vecchia_predictor.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>

#include "levgp/model/leveraged_gp.h"

namespace levgp {
namespace {

struct Data {
  Eigen::MatrixXd x, y, test;
};

Data Random(int n, int q, unsigned seed) {
  std::mt19937 engine(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 0.1);
  Data d{Eigen::MatrixXd(n, 2), Eigen::MatrixXd(n, 2), Eigen::MatrixXd(q, 2)};
  for (int i = 0; i < n; ++i) {
    d.x.row(i) << u(engine), u(engine);
    d.y(i, 0) = std::sin(5 * d.x(i, 0)) * std::cos(3 * d.x(i, 1)) + normal(engine);
    d.y(i, 1) = d.x(i, 0) - d.x(i, 1) + normal(engine);
  }
  for (int i = 0; i < q; ++i) d.test.row(i) << u(engine), u(engine);
  return d;
}

// Kriged from every training sample, the neighbour prediction is the exact GP's (the dense
// facade, itself checked against scikit-learn), at any leverages, for every kernel family.
TEST(VecchiaPredictorTest, WithEverySampleEqualsTheDenseGP) {
  const Data d = Random(120, 40, 3);
  std::mt19937 engine(4);
  std::uniform_real_distribution<double> u(0.1, 1.0);
  Eigen::VectorXd g(120);
  for (int i = 0; i < 120; ++i) g[i] = u(engine);
  Kernel ard = Kernel::Matern(0.8, 0.05, 0.02, 1);
  ard.set_input_scales({1.0, 0.5});
  for (const Kernel& kernel :
       {Kernel::SquaredExponential(1.0, 0.04, 0.01), Kernel::Matern(1.2, 0.09, 0.03, 0), ard,
        Kernel::Wendland(1.0, 0.5, 0.02, 1)}) {
    for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
      LeveragedGP::Options options;
      options.likelihood.solver = SolverType::kDense;
      options.model.centre_outputs = false;
      options.model.modulation = modulation;
      LeveragedGP dense(kernel, options);
      std::string error;
      ASSERT_TRUE(dense.Condition(d.x, d.y, g, &error)) << error;
      Prediction reference;
      ASSERT_TRUE(dense.Predict(d.test, &reference, &error)) << error;
      const VecchiaPredictor predictor(d.x, d.y, g, kernel, modulation, 500, 2);
      EXPECT_EQ(predictor.num_conditioning(), 120);
      Eigen::MatrixXd mean;
      Eigen::VectorXd variance;
      ASSERT_TRUE(predictor.Predict(d.test, {}, &mean, &variance, &error)) << error;
      EXPECT_LT((mean - reference.mean).lpNorm<Eigen::Infinity>(), 1e-8) << kernel.Name();
      EXPECT_LT((variance - reference.variance.col(0)).lpNorm<Eigen::Infinity>(), 1e-8)
          << kernel.Name();
    }
  }
}

// A sample at leverage 0 carries nothing to a test point (M(1, 0) = 0): leaving it out of the
// tree changes no prediction, and `exclude` leaves one sample out as a smaller training set does.
TEST(VecchiaPredictorTest, ZeroLeverageAndExcludedSamplesCarryNothing) {
  const Data d = Random(80, 10, 5);
  const Kernel kernel = Kernel::Matern(1.0, 0.05, 0.02, 1);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(80);
  g[7] = 0.0;
  const VecchiaPredictor with_zero(d.x, d.y, g, kernel, Modulation::kSmooth, 100);
  EXPECT_EQ(with_zero.num_conditioning(), 79);
  Eigen::MatrixXd x_without(79, 2), y_without(79, 2);
  for (int i = 0, r = 0; i < 80; ++i)
    if (i != 7) {
      x_without.row(r) = d.x.row(i);
      y_without.row(r++) = d.y.row(i);
    }
  const VecchiaPredictor without(x_without, y_without, Eigen::VectorXd::Ones(79), kernel,
                                 Modulation::kSmooth, 100);
  Eigen::MatrixXd a, b, c;
  Eigen::VectorXd va, vb, vc;
  std::string error;
  ASSERT_TRUE(with_zero.Predict(d.test, {}, &a, &va, &error)) << error;
  ASSERT_TRUE(without.Predict(d.test, {}, &b, &vb, &error)) << error;
  EXPECT_LT((a - b).lpNorm<Eigen::Infinity>(), 1e-10);
  EXPECT_LT((va - vb).lpNorm<Eigen::Infinity>(), 1e-10);
  const VecchiaPredictor all(d.x, d.y, Eigen::VectorXd::Ones(80), kernel, Modulation::kSmooth, 100);
  const Eigen::MatrixXd at_seven = d.x.row(7);
  ASSERT_TRUE(all.Predict(at_seven, {7}, &c, &vc, &error)) << error;
  ASSERT_TRUE(without.Predict(at_seven, {}, &b, &vb, &error)) << error;
  EXPECT_LT((c - b).lpNorm<Eigen::Infinity>(), 1e-10);
  EXPECT_NEAR(vc[0], vb[0], 1e-10);
}

}  // namespace
}  // namespace levgp
