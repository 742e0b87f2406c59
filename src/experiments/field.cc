#include "levgp/experiments/field.h"

#include <algorithm>
#include <cmath>
#include <random>

namespace levgp {

RandomField::RandomField(int dim, double signal_variance, double length_scale, int features,
                         std::uint64_t seed)
    : frequencies_(features, dim),
      phases_(features),
      amplitude_(std::sqrt(2.0 * signal_variance / features)) {
  std::mt19937_64 engine(seed);
  std::normal_distribution<double> normal(0.0, 1.0 / length_scale);
  std::uniform_real_distribution<double> uniform(0.0, 2.0 * M_PI);
  for (int f = 0; f < features; ++f) {
    for (int d = 0; d < dim; ++d) frequencies_(f, d) = normal(engine);
    phases_[f] = uniform(engine);
  }
}

double RandomField::Evaluate(const double* x) const {
  double sum = 0.0;
  for (Eigen::Index f = 0; f < frequencies_.rows(); ++f) {
    double phase = phases_[f];
    for (Eigen::Index d = 0; d < frequencies_.cols(); ++d) phase += frequencies_(f, d) * x[d];
    sum += std::cos(phase);
  }
  return amplitude_ * sum;
}

Eigen::VectorXd RandomField::Evaluate(const Eigen::MatrixXd& points) const {
  Eigen::VectorXd values(points.rows());
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    const Eigen::VectorXd x = points.row(i).transpose();
    values[i] = Evaluate(x.data());
  }
  return values;
}

FieldProblem MakeFieldProblem(const FieldOptions& options) {
  // Independent streams for the two fields, the locations, the outlier choice and the noise, so
  // that changing the outlier rate leaves the sensors and the fields as they were.
  std::mt19937_64 seeds(options.seed);
  const RandomField reference(2, options.signal_variance, options.length_scale, options.features,
                              seeds());
  const RandomField other(2, options.signal_variance, options.length_scale, options.features,
                          seeds());
  std::mt19937_64 locations(seeds()), choice(seeds()), noise(seeds());
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, options.noise_sd);
  FieldProblem p;
  const int n = options.sensors;
  p.inputs.resize(n, 2);
  p.outputs.resize(n, 1);
  p.is_outlier.assign(n, false);
  for (int i = 0; i < n; ++i) {
    p.inputs(i, 0) = uniform(locations);
    p.inputs(i, 1) = uniform(locations);
  }
  // Exactly round(rate n) outliers, at a random subset of the sensors.
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), choice);
  const int outliers = static_cast<int>(std::lround(options.outlier_rate * n));
  for (int k = 0; k < outliers && k < n; ++k) p.is_outlier[order[k]] = true;
  for (int i = 0; i < n; ++i) {
    const double x[2] = {p.inputs(i, 0), p.inputs(i, 1)};
    p.outputs(i, 0) = (p.is_outlier[i] ? other : reference).Evaluate(x) + normal(noise);
  }
  const int g = options.grid;
  p.grid_inputs.resize(g * g, 2);
  for (int a = 0; a < g; ++a) {
    for (int b = 0; b < g; ++b) {
      p.grid_inputs(a * g + b, 0) = (a + 0.5) / g;
      p.grid_inputs(a * g + b, 1) = (b + 0.5) / g;
    }
  }
  p.grid_truth = reference.Evaluate(p.grid_inputs);
  return p;
}

double Rmse(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return a.size() == 0 ? 0.0 : std::sqrt((a - b).squaredNorm() / a.size());
}

void DetectionScores(const Eigen::VectorXd& leverage, const std::vector<bool>& is_outlier,
                     double threshold, double* recall, double* precision) {
  int true_positive = 0, flagged = 0, outliers = 0;
  for (Eigen::Index i = 0; i < leverage.size(); ++i) {
    const bool flag = leverage[i] < threshold;
    flagged += flag;
    outliers += is_outlier[i];
    true_positive += flag && is_outlier[i];
  }
  *recall = outliers > 0 ? static_cast<double>(true_positive) / outliers : 1.0;
  *precision = flagged > 0 ? static_cast<double>(true_positive) / flagged : 1.0;
}

}  // namespace levgp
