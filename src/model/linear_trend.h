// Private: the plane of LeveragedGP's linear prior mean (MeanFunction::kLinear).
#ifndef LEVGP_SRC_MODEL_LINEAR_TREND_H_
#define LEVGP_SRC_MODEL_LINEAR_TREND_H_

#include <Eigen/Core>

namespace levgp {
namespace internal {

/// The plane a + B x of least absolute deviations of each output column from the inputs: (d + 1)
/// x m, the intercepts in row 0. Absolute deviations, not squares, so that the gross errors the
/// robust fit is for do not tilt it (a fifth of the samples shifted by many sds moves a least
/// squares plane, not this one). Iteratively reweighted least squares; deterministic.
Eigen::MatrixXd LeastAbsolutePlane(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_MODEL_LINEAR_TREND_H_
