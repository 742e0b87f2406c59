#include "model/linear_trend.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace levgp {
namespace internal {

Eigen::MatrixXd LeastAbsolutePlane(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs) {
  const Eigen::Index n = inputs.rows(), d = inputs.cols();
  // Centred and scaled columns keep the normal equations well conditioned for inputs in metres.
  const Eigen::RowVectorXd centre = inputs.colwise().mean();
  Eigen::RowVectorXd spread =
      ((inputs.rowwise() - centre).array().square().colwise().sum() / std::max<Eigen::Index>(n, 1))
          .sqrt();
  for (Eigen::Index j = 0; j < d; ++j)
    if (!(spread[j] > 0.0)) spread[j] = 1.0;
  Eigen::MatrixXd design(n, d + 1);
  design.col(0).setOnes();
  design.rightCols(d) = (inputs.rowwise() - centre).array().rowwise() / spread.array();
  Eigen::MatrixXd plane(d + 1, outputs.cols());
  constexpr int kIterations = 100;
  for (Eigen::Index o = 0; o < outputs.cols(); ++o) {
    const Eigen::VectorXd y = outputs.col(o);
    const double scale = std::max(y.cwiseAbs().maxCoeff(), 1e-300);
    Eigen::VectorXd beta = Eigen::VectorXd::Zero(d + 1);
    Eigen::VectorXd weight = Eigen::VectorXd::Ones(n);
    for (int iteration = 0; iteration < kIterations; ++iteration) {
      const Eigen::MatrixXd normal =
          design.transpose() * weight.asDiagonal() * design +
          1e-12 * Eigen::MatrixXd::Identity(d + 1, d + 1) * static_cast<double>(n);
      const Eigen::VectorXd next = normal.ldlt().solve(design.transpose() * weight.cwiseProduct(y));
      const double step = (next - beta).cwiseAbs().maxCoeff();
      beta = next;
      // |r|^-1, floored so that samples on the plane do not take all the weight.
      weight = ((y - design * beta).cwiseAbs().array().max(1e-9 * scale)).inverse().matrix();
      if (step <= 1e-12 * scale) break;
    }
    // Back to the inputs' own units: a + sum_j b_j (x_j - c_j) / s_j.
    const Eigen::VectorXd slopes = beta.tail(d).array() / spread.transpose().array();
    plane(0, o) = beta[0] - centre.dot(slopes);
    plane.col(o).tail(d) = slopes;
  }
  return plane;
}

}  // namespace internal
}  // namespace levgp
