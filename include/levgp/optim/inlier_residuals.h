// How far each sample (or group of samples) lies from the GP predictive given the inliers of a
// binary leverage vector: the standardised residuals the robust start trims and flags by, leave
// one out, leave a block of neighbours out, and whole groups (trajectories) at once.
#ifndef LEVGP_OPTIM_INLIER_RESIDUALS_H_
#define LEVGP_OPTIM_INLIER_RESIDUALS_H_

#include <Eigen/Core>
#include <vector>

#include "levgp/export.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {

/// Standardised residual of every sample from the inliers S = {leverage > 0.5} of a binary
/// leverage vector, at which *likelihood has just been evaluated: leave-one-out within S for
/// i in S, the noisy GP predictive from S for i outside (R&W Eqs. 5.12 and 2.24). n x m. On the
/// sparse path the predictive variance outside S conditions on the sample's neighbours in S only
/// (never below the exact variance, so |z| never above the exact one); everything else is exact.
LEVGP_EXPORT Eigen::MatrixXd ResidualsFromInliers(const MarginalLikelihood& likelihood,
                                                  const Eigen::VectorXd& leverage);

/// Standardised residual of every sample from the inliers S = {leverage > 0.5} with its
/// `neighbours` nearest samples of S left out too (nearest by the kernel: largest B_ij, ties to the
/// lower index), at which *likelihood has just been evaluated. n x m. Dense path: exact (the
/// conditional of the block given the rest of S, from K^-1). Sparse path: the predictive from the
/// sample's next `max_given` nearest neighbours in S within the support (the full-scale model's
/// taper support, with its approximated B); NaN for a sample with fewer than 2 x neighbours
/// inliers in its support (no evidence beyond leave-one-out). Conditioning on fewer inliers than
/// all never makes the predictive more confident.
LEVGP_EXPORT Eigen::MatrixXd BlockResidualsFromInliers(const MarginalLikelihood& likelihood,
                                                       const Eigen::VectorXd& leverage,
                                                       int neighbours, int max_given = 150);

/// For every group of samples (lists of rows, e.g. the samples of one trajectory): the squared
/// Mahalanobis distance of the group's outputs from their joint GP predictive given the inliers
/// S = {leverage > 0.5} outside the group, summed over the outputs; *dof (optional) gets its
/// degrees of freedom, the group's size times the outputs (a chi-square's under the right
/// kernel). The predictive conditions on the group's `max_given` nearest inliers (largest B to
/// any member; on the sparse and full-scale paths among the members' neighbours in the support),
/// which never makes it more confident than conditioning on all of S. Groups are judged whole, so
/// a trajectory whose every sample is a little off (a novice) adds up its evidence. Needs the
/// kernel set in *likelihood, not an evaluation.
LEVGP_EXPORT Eigen::VectorXd GroupResidualsFromInliers(const MarginalLikelihood& likelihood,
                                                       const Eigen::VectorXd& leverage,
                                                       const std::vector<std::vector<int>>& groups,
                                                       int max_given = 150,
                                                       Eigen::VectorXd* dof = nullptr);

}  // namespace levgp

#endif  // LEVGP_OPTIM_INLIER_RESIDUALS_H_
