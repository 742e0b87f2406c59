// The smooth modulation's halves, shared by the likelihood's evaluation, gradients and full-scale
// prediction (marginal_likelihood.cc, likelihood_gradients.cc, full_scale_predict.cc).
#ifndef LEVGP_SRC_LIKELIHOOD_MODULATION_HALVES_H_
#define LEVGP_SRC_LIKELIHOOD_MODULATION_HALVES_H_

#include <Eigen/Core>

namespace levgp {
namespace internal {

// q = cos(pi/2 g) and p = sin(pi/2 g) of the smooth modulation, exactly 0 and 1 at binary g;
// *binary: whether every g is 0 or 1.
void ModulationHalves(const Eigen::VectorXd& leverage, Eigen::VectorXd* q, Eigen::VectorXd* p,
                      bool* binary);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LIKELIHOOD_MODULATION_HALVES_H_
