#include "levgp/optim/hyperparameter_fit.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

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
  EXPECT_LT(e.log_hyper_gradient.lpNorm<Eigen::Infinity>(), 1e-3 * std::abs(e.log_marginal_likelihood))
      << e.log_hyper_gradient.transpose();
}

TEST(HyperparameterFit, HoldsFixedHyperparametersAndRefusesUnknownNames) {
  const FieldProblem p = CleanField(100, 5);
  Kernel kernel = Kernel::SquaredExponential(1.0, 0.05, 0.3);
  MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth);
  HyperparameterFit::Options options;
  options.fixed = {"w2"};
  HyperparameterFit::Summary summary;
  ASSERT_TRUE(HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel,
                                             &summary));
  EXPECT_EQ(kernel.noise_variance(), 0.3);
  EXPECT_NE(kernel.length_scale2(), 0.05);
  options.fixed = {"radius"};
  EXPECT_FALSE(HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel,
                                              &summary));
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
  ASSERT_TRUE(HyperparameterFit(options).Fit(&likelihood, Eigen::VectorXd::Ones(100), &kernel,
                                             &summary));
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
    EXPECT_TRUE(HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(x.rows()), &kernel,
                                        &summary));
    return kernel;
  };
  const Kernel unit = fit(p.inputs, p.outputs);
  const Kernel metres = fit(500.0 * p.inputs, 1000.0 * p.outputs);
  EXPECT_NEAR(metres.noise_variance() / 1e6, unit.noise_variance(), 1e-3 * unit.noise_variance());
  EXPECT_NEAR(metres.length_scale2() / 2.5e5, unit.length_scale2(), 1e-3 * unit.length_scale2());
}

}  // namespace
}  // namespace levgp
