#include "levgp/optim/hyperparameter_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "levgp/experiments/field.h"

namespace levgp {
namespace {

FieldProblem CleanField(int n, unsigned seed) {
  FieldOptions options;
  options.sensors = n;
  options.outlier_rate = 0.0;
  options.length_scale = 0.15;
  options.noise_sd = 0.1;
  options.seed = seed;
  return MakeFieldProblem(options);
}

TEST(HyperparameterFit, RecoversTheGeneratingNoiseAndLengthScale) {
  const FieldProblem p = CleanField(300, 3);
  Kernel kernel = InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs);
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth);
  HyperparameterFit::Summary summary;
  ASSERT_TRUE(HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(300), &kernel, &summary))
      << summary.message;
  EXPECT_GT(summary.final_log_marginal_likelihood, summary.initial_log_marginal_likelihood);
  EXPECT_NEAR(std::sqrt(kernel.noise_variance()), 0.1, 0.02) << summary.BriefReport();
  EXPECT_NEAR(std::sqrt(kernel.length_scale2()), 0.15, 0.05) << summary.BriefReport();
  // The likelihood is left at the fitted kernel.
  EXPECT_EQ(likelihood.kernel().noise_variance(), kernel.noise_variance());
}

TEST(HyperparameterFit, TheOptimumHasAVanishingGradient) {
  const FieldProblem p = CleanField(150, 4);
  Kernel kernel = InitialKernel(KernelType::kWendland, p.inputs, p.outputs);
  LikelihoodOptions options;
  options.solver = SolverType::kCholmod;
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth, options);
  HyperparameterFit::Summary summary;
  ASSERT_TRUE(HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(150), &kernel, &summary))
      << summary.message;
  LikelihoodEvaluation e;
  std::string error;
  ASSERT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(150), false, true, &e, &error));
  EXPECT_LT(e.log_hyper_gradient.lpNorm<Eigen::Infinity>(),
            1e-3 * std::abs(e.log_marginal_likelihood))
      << e.log_hyper_gradient.transpose();
}

TEST(HyperparameterFit, RadiusForNeighboursCountsTheSamples) {
  const FieldProblem p = CleanField(4000, 8);
  const Kernel kernel = InitialKernel(KernelType::kWendland, p.inputs, p.outputs);
  for (double neighbours : {30.0, 150.0}) {
    const double radius = RadiusForNeighbours(p.inputs, kernel, neighbours);
    // Count by brute force over every pair.
    long long inside = 0;
    for (int a = 0; a < 4000; ++a)
      for (int b = 0; b < 4000; ++b)
        inside += a != b && (p.inputs.row(a) - p.inputs.row(b)).norm() < radius;
    EXPECT_NEAR(inside / 4000.0, neighbours, 0.1 * neighbours) << "radius " << radius;
  }
  EXPECT_NEAR(kernel.support_radius(), RadiusForNeighbours(p.inputs, kernel, 30.0), 1e-12);
  // Halving the ARD scales doubles every distance, so the radius.
  Kernel scaled = kernel;
  scaled.set_input_scales({0.5, 0.5});
  EXPECT_NEAR(RadiusForNeighbours(p.inputs, scaled, 30.0),
              2.0 * RadiusForNeighbours(p.inputs, kernel, 30.0), 1e-12);
  // More neighbours than samples: the ball holds them all.
  const Eigen::MatrixXd few = p.inputs.topRows(10);
  const double all = RadiusForNeighbours(few, kernel, 50.0);
  for (int a = 0; a < 10; ++a)
    for (int b = 0; b < 10; ++b) EXPECT_LT((few.row(a) - few.row(b)).norm(), all);
}

// A smooth, nearly noise-free field wants a wide support; on the sparse path the radius must stay
// where the ball holds max_mean_neighbours samples, and is free without the cap.
TEST(HyperparameterFit, CapsTheRadiusOnTheSparsePath) {
  FieldOptions field;
  field.sensors = 600;
  field.outlier_rate = 0.0;
  field.length_scale = 0.5;
  field.noise_sd = 0.01;
  field.seed = 9;
  const FieldProblem p = MakeFieldProblem(field);
  LikelihoodOptions sparse;
  sparse.solver = SolverType::kCholmod;
  for (double cap : {40.0, 0.0}) {
    Kernel kernel = InitialKernel(KernelType::kWendland, p.inputs, p.outputs);
    MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth, sparse);
    HyperparameterFit::Options options;
    options.max_mean_neighbours = cap;
    HyperparameterFit::Summary summary;
    ASSERT_TRUE(
        HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(600), &kernel, &summary))
        << summary.message;
    const double capped = RadiusForNeighbours(p.inputs, kernel, 40.0);
    if (cap > 0.0) {
      EXPECT_LE(kernel.support_radius(), capped * (1 + 1e-9)) << summary.BriefReport();
    } else {
      EXPECT_GT(kernel.support_radius(), 1.5 * capped) << summary.BriefReport();
    }
  }
}

TEST(HyperparameterFit, HoldsFixedHyperparametersAndRefusesUnknownNames) {
  const FieldProblem p = CleanField(100, 5);
  Kernel kernel = Kernel::SquaredExponential(1.0, 0.05, 0.3);
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth);
  HyperparameterFit::Options options;
  options.fixed = {"w2"};
  HyperparameterFit::Summary summary;
  ASSERT_TRUE(
      HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel, &summary));
  EXPECT_EQ(kernel.noise_variance(), 0.3);
  EXPECT_NE(kernel.length_scale2(), 0.05);
  options.fixed = {"radius"};
  EXPECT_FALSE(
      HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel, &summary));
  EXPECT_NE(summary.message.find("radius"), std::string::npos);
}

TEST(HyperparameterFit, StaysInsideItsBounds) {
  const FieldProblem p = CleanField(100, 6);
  Kernel kernel = Kernel::SquaredExponential(1.0, 0.05, 0.05);
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth);
  HyperparameterFit::Options options;
  options.lower_log_bounds = Eigen::Vector3d(std::log(0.5), std::log(0.04), std::log(0.04));
  options.upper_log_bounds = Eigen::Vector3d(std::log(2.0), std::log(0.06), std::log(0.06));
  HyperparameterFit::Summary summary;
  ASSERT_TRUE(
      HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel, &summary));
  EXPECT_GE(kernel.noise_variance(), 0.04 * (1 - 1e-9));
  EXPECT_LE(kernel.noise_variance(), 0.06 * (1 + 1e-9));
  EXPECT_LE(kernel.length_scale2(), 0.06 * (1 + 1e-9));
}

// Output units must not matter: scaling y by c scales g2 and w2 by c^2 and keeps l2.
TEST(HyperparameterFit, IsEquivariantInTheUnitsOfInputsAndOutputs) {
  const FieldProblem p = CleanField(120, 7);
  auto fit = [](const Eigen::MatrixXd& x, const Eigen::MatrixXd& y) {
    Kernel kernel = InitialKernel(KernelType::kSquaredExponential, x, y);
    MarginalLikelihood likelihood(x, y, kernel, Modulation::kSmooth);
    HyperparameterFit::Summary summary;
    EXPECT_TRUE(
        HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(x.rows()), &kernel, &summary));
    return kernel;
  };
  const Kernel unit = fit(p.inputs, p.outputs);
  const Kernel metres = fit(500.0 * p.inputs, 1000.0 * p.outputs);
  EXPECT_NEAR(metres.noise_variance() / 1e6, unit.noise_variance(), 1e-3 * unit.noise_variance());
  EXPECT_NEAR(metres.length_scale2() / 2.5e5, unit.length_scale2(), 1e-3 * unit.length_scale2());
}

// The full-scale model has no hyperparameter gradient. Ceres used to fail at its first gradient
// and the start kernel came back as if fitted (the plain GP of the navigation experiment above
// 5,000 samples ran unfitted); now the fit says so.
TEST(HyperparameterFit, RefusesTheFullScaleModelInsteadOfReturningTheStart) {
  const FieldProblem p = CleanField(200, 6);
  Kernel kernel = InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs);
  LikelihoodOptions options;
  options.solver = SolverType::kFullScale;
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth, options);
  ASSERT_TRUE(likelihood.is_full_scale());
  HyperparameterFit::Summary summary;
  EXPECT_FALSE(HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(200), &kernel, &summary));
  EXPECT_NE(summary.message.find("full-scale"), std::string::npos) << summary.message;
}

}  // namespace
}  // namespace levgp
