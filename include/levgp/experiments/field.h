// Synthetic sensory fields with outliers (the paper's Fig. 4-5 set-up).
//
// The reference field is a sample of a zero-mean GP with the squared exponential kernel on [0,
// 1]^2, drawn as random Fourier features (Rahimi & Recht 2007) so that it can be evaluated
// anywhere, at any number of sensors, in O(features) per point. Outliers read an independent field
// of the same kind.
#ifndef LEVGP_EXPERIMENTS_FIELD_H_
#define LEVGP_EXPERIMENTS_FIELD_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// A GP sample path f(x) = sqrt(2 g2 / F) sum_f cos(w_f . x + b_f), w ~ N(0, I / l^2), b ~ U[0, 2
/// pi).
class LEVGP_EXPORT RandomField {
 public:
  RandomField(int dim, double signal_variance, double length_scale, int features,
              std::uint64_t seed);
  double Evaluate(const double* x) const;
  Eigen::VectorXd Evaluate(const Eigen::MatrixXd& points) const;

 private:
  Eigen::MatrixXd frequencies_;  // features x dim
  Eigen::VectorXd phases_;
  double amplitude_;
};

/// Settings of a synthetic field problem (MakeFieldProblem).
struct LEVGP_EXPORT FieldOptions {
  int sensors = 200;             ///< n, sensor locations uniform on [0, 1]^2.
  double outlier_rate = 0.1;     ///< Share of sensors that read the independent field.
  double signal_variance = 1.0;  ///< g2 of both fields.
  double length_scale = 0.12;    ///< l of both fields (l2 = 0.0144).
  double noise_sd = 0.1;         ///< Sensor noise, on inliers and outliers alike.
  int grid = 30;                 ///< Reconstruction error on a grid x grid lattice of [0, 1]^2.
  int features = 1000;           ///< Random Fourier features per field.
  std::uint64_t seed = 1;
};

/// Sensors, their readings and outlier flags, and the reference field on a lattice.
struct LEVGP_EXPORT FieldProblem {
  Eigen::MatrixXd inputs;        ///< n x 2 sensor locations.
  Eigen::MatrixXd outputs;       ///< n x 1 readings.
  std::vector<bool> is_outlier;  ///< Per sensor.
  Eigen::MatrixXd grid_inputs;   ///< grid^2 x 2.
  Eigen::VectorXd grid_truth;    ///< Reference field on the grid.
};

/// Deterministic in options (seed included): the same options give the same problem bit for bit.
LEVGP_EXPORT FieldProblem MakeFieldProblem(const FieldOptions& options);

/// Root mean square of a - b.
LEVGP_EXPORT double Rmse(const Eigen::VectorXd& a, const Eigen::VectorXd& b);

/// Recall and precision of flagged (leverage < threshold) against the true outliers. With nothing
/// flagged precision is 1 by convention (no false alarm); with no outliers recall is 1.
LEVGP_EXPORT void DetectionScores(const Eigen::VectorXd& leverage,
                                  const std::vector<bool>& is_outlier, double threshold,
                                  double* recall, double* precision);

}  // namespace levgp

#endif  // LEVGP_EXPERIMENTS_FIELD_H_
