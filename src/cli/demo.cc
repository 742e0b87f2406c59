// levgp demo: two small, seeded demonstrations of what leverages do.
//  (1) The paper's Fig. 1 in 1-D: a negative example (leverage -1) pushes the fit away from itself.
//  (2) A smooth 2-D field with outlying sensors: the robust fit against a plain GP.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include "commands.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace cli {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A smooth random field on R^2 with (approximately) the law of a zero-mean GP with a squared
// exponential kernel of the given length scale and unit variance: random Fourier features
// (Rahimi & Recht 2007), f(x) = sqrt(2/F) sum_k a_k cos(w_k . x + b_k), w_k ~ N(0, I / length^2).
class RandomField {
 public:
  RandomField(double length_scale, int features, std::mt19937_64* rng) {
    std::normal_distribution<double> normal(0.0, 1.0);
    std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
    for (int k = 0; k < features; ++k) {
      Feature feature;
      feature.w0 = normal(*rng) / length_scale;
      feature.w1 = normal(*rng) / length_scale;
      feature.b = phase(*rng);
      feature.a = normal(*rng);
      features_.push_back(feature);
    }
  }

  double operator()(double x0, double x1) const {
    double sum = 0.0;
    for (const Feature& f : features_) sum += f.a * std::cos(f.w0 * x0 + f.w1 * x1 + f.b);
    return sum * std::sqrt(2.0 / static_cast<double>(features_.size()));
  }

 private:
  struct Feature {
    double w0, w1, b, a;
  };
  std::vector<Feature> features_;
};

// A plain GP (all leverages 1) with hyperparameters fitted by maximum marginal likelihood.
bool PlainGp(const Eigen::MatrixXd& inputs, const Eigen::VectorXd& outputs,
             std::unique_ptr<LeveragedGP>* model, std::string* error) {
  Kernel kernel = InitialKernel(KernelType::kSquaredExponential, inputs, outputs);
  LeveragedGP::Options options;
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(inputs.rows());
  MarginalLikelihood likelihood(inputs, outputs, kernel, options.model.modulation,
                                options.likelihood);
  HyperparameterFit fit(options.hyperparameters.fit_options);
  HyperparameterFit::Summary summary;
  if (!fit.Fit(&likelihood, ones, &kernel, &summary)) {
    *error = "hyperparameter fit failed: " + summary.message;
    return false;
  }
  *model = std::make_unique<LeveragedGP>(kernel, options);
  return (*model)->Condition(inputs, outputs, ones, error);
}

double Rmse(const LeveragedGP& model, const Eigen::MatrixXd& grid, const Eigen::VectorXd& truth,
            std::string* error, bool* ok) {
  Prediction prediction;
  *ok = model.Predict(grid, &prediction, error);
  if (!*ok) return 0.0;
  return std::sqrt((prediction.mean.col(0) - truth).squaredNorm() /
                   static_cast<double>(truth.size()));
}

int NegativeExampleDemo() {
  std::printf("(1) A negative example, the paper's Fig. 1 in 1-D\n");
  // Positive samples of sin(2 pi x) with a gap in the middle, and one negative example in the gap.
  const std::vector<double> xs = {0.0, 0.1, 0.2, 0.3, 0.7, 0.8, 0.9, 1.0};
  const double negative_x = 0.5;
  const double negative_y = 0.8;
  const int n = static_cast<int>(xs.size());
  Eigen::MatrixXd positive_inputs(n, 1), all_inputs(n + 1, 1);
  Eigen::MatrixXd positive_outputs(n, 1), all_outputs(n + 1, 1);
  for (int i = 0; i < n; ++i) {
    positive_inputs(i, 0) = all_inputs(i, 0) = xs[i];
    positive_outputs(i, 0) = all_outputs(i, 0) = std::sin(2.0 * kPi * xs[i]);
  }
  all_inputs(n, 0) = negative_x;
  all_outputs(n, 0) = negative_y;
  Eigen::VectorXd all_leverage = Eigen::VectorXd::Ones(n + 1);
  all_leverage[n] = -1.0;

  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.15 * 0.15, 1e-4);
  LeveragedGP::Options options;
  LeveragedGP without(kernel, options);
  LeveragedGP with(kernel, options);
  std::string error;
  if (!without.Condition(positive_inputs, positive_outputs, Eigen::VectorXd::Ones(n), &error) ||
      !with.Condition(all_inputs, all_outputs, all_leverage, &error)) {
    return Fail(kExitFailure, "demo (1): " + error);
  }
  Eigen::MatrixXd test(7, 1);
  test << 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65;
  Prediction p_without, p_with;
  if (!without.Predict(test, &p_without, &error) || !with.Predict(test, &p_with, &error)) {
    return Fail(kExitFailure, "demo (1): " + error);
  }
  std::printf(
      "    8 positive samples of sin(2 pi x) (gap 0.3..0.7), negative example at (%.2f, %.2f),\n"
      "    SE kernel g2=1, l2=0.0225, w2=1e-4\n",
      negative_x, negative_y);
  std::printf("    %6s  %18s  %18s\n", "x", "mean (positives)", "mean (+ negative)");
  for (int i = 0; i < test.rows(); ++i) {
    std::printf("    %6.2f  %18.4f  %18.4f\n", test(i, 0), p_without.mean(i, 0), p_with.mean(i, 0));
  }
  const int mid = 3;
  std::printf("    at x = %.2f the distance to the negative sample grows from %.3f to %.3f\n\n",
              negative_x, std::abs(p_without.mean(mid, 0) - negative_y),
              std::abs(p_with.mean(mid, 0) - negative_y));
  return kExitSuccess;
}

int OutlierFieldDemo(const DemoArgs& args) {
  const auto start = std::chrono::steady_clock::now();
  std::mt19937_64 rng(args.seed);
  const RandomField field(0.25, 300, &rng);
  const RandomField outlier_field(0.25, 300, &rng);
  const double noise = 0.05;
  const int n = args.sensors;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);

  Eigen::MatrixXd inputs(n, 2);
  Eigen::VectorXd outputs(n);
  std::vector<bool> is_outlier(n, false);
  const int num_outliers = static_cast<int>(std::lround(args.outlier_share * n));
  for (int i = 0; i < n; ++i) {
    inputs(i, 0) = unit(rng);
    inputs(i, 1) = unit(rng);
  }
  // The first num_outliers of a random permutation are outliers.
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  for (int k = 0; k < num_outliers; ++k) is_outlier[order[k]] = true;
  for (int i = 0; i < n; ++i) {
    const double x0 = inputs(i, 0), x1 = inputs(i, 1);
    outputs[i] = (is_outlier[i] ? outlier_field(x0, x1) : field(x0, x1)) + noise * normal(rng);
  }
  std::vector<int> clean_rows;
  for (int i = 0; i < n; ++i) {
    if (!is_outlier[i]) clean_rows.push_back(i);
  }
  Eigen::MatrixXd clean_inputs(clean_rows.size(), 2);
  Eigen::VectorXd clean_outputs(clean_rows.size());
  for (size_t k = 0; k < clean_rows.size(); ++k) {
    clean_inputs.row(k) = inputs.row(clean_rows[k]);
    clean_outputs[k] = outputs[clean_rows[k]];
  }

  const int side = 30;
  Eigen::MatrixXd grid(side * side, 2);
  Eigen::VectorXd truth(side * side);
  for (int a = 0; a < side; ++a) {
    for (int b = 0; b < side; ++b) {
      const int k = a * side + b;
      grid(k, 0) = (a + 0.5) / side;
      grid(k, 1) = (b + 0.5) / side;
      truth[k] = field(grid(k, 0), grid(k, 1));
    }
  }

  std::printf("(2) A smooth 2-D field with outlying sensors\n");
  std::printf(
      "    %d sensors on [0,1]^2, %d outliers (%.0f%%) drawn from an independent field, noise "
      "sd %.2f, seed %llu\n",
      n, num_outliers, 100.0 * args.outlier_share, noise,
      static_cast<unsigned long long>(args.seed));

  std::string error;
  std::unique_ptr<LeveragedGP> plain, clean;
  if (!PlainGp(inputs, outputs, &plain, &error)) return Fail(kExitFailure, "plain GP: " + error);
  if (!PlainGp(clean_inputs, clean_outputs, &clean, &error)) {
    return Fail(kExitFailure, "clean-data GP: " + error);
  }
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.seed = args.seed;
  LeveragedGP robust(InitialKernel(KernelType::kSquaredExponential, inputs, outputs), options);
  LeveragedGP::Summary summary;
  if (!robust.Fit(inputs, outputs, &summary)) {
    return Fail(kExitFailure, "robust fit: " + summary.message);
  }

  bool ok = true;
  const double rmse_plain = Rmse(*plain, grid, truth, &error, &ok);
  if (!ok) return Fail(kExitFailure, "plain GP: " + error);
  const double rmse_clean = Rmse(*clean, grid, truth, &error, &ok);
  if (!ok) return Fail(kExitFailure, "clean-data GP: " + error);
  const double rmse_robust = Rmse(robust, grid, truth, &error, &ok);
  if (!ok) return Fail(kExitFailure, "robust fit: " + error);

  int flagged = 0, true_positive = 0;
  for (int i = 0; i < n; ++i) {
    if (robust.leverage()[i] < 0.5) {
      ++flagged;
      if (is_outlier[i]) ++true_positive;
    }
  }
  const double recall = num_outliers > 0 ? static_cast<double>(true_positive) / num_outliers : 1.0;
  const double precision = flagged > 0 ? static_cast<double>(true_positive) / flagged : 1.0;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  std::printf("    RMSE against the true field on a %dx%d grid:\n", side, side);
  std::printf("      plain GP (all leverages 1)     %.4f\n", rmse_plain);
  std::printf("      GP on the clean sensors only   %.4f   (the oracle)\n", rmse_clean);
  std::printf("      robust leveraged GP            %.4f\n", rmse_robust);
  std::printf("    outliers flagged (leverage < 0.5): %d; recall %.2f (%d of %d), precision %.2f\n",
              flagged, recall, true_positive, num_outliers, precision);
  std::printf("    robust fit: %s\n", summary.BriefReport().c_str());
  std::printf("    %.1f s\n", seconds);
  return kExitSuccess;
}

}  // namespace

int RunDemo(const DemoArgs& args) {
  std::printf("levgp demo\n\n");
  const int code = NegativeExampleDemo();
  if (code != kExitSuccess) return code;
  return OutlierFieldDemo(args);
}

}  // namespace cli
}  // namespace levgp
