// The scores the robust start's trims and flags compare with their thresholds: per-sample scores
// from standardised residuals, their global and local robust spreads, group scores and the trim.
// Private to optim/ (robust_start.cc).
#ifndef LEVGP_SRC_OPTIM_FLAG_SCORES_H_
#define LEVGP_SRC_OPTIM_FLAG_SCORES_H_

#include <Eigen/Core>
#include <vector>

#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {
namespace internal {

// The median (the mean of the two middle values for an even count).
double Median(std::vector<double> values);
// The standard normal distribution function.
double NormalCdf(double z);
// One score per sample from its standardised residuals over m outputs: the root mean square of
// z / scale.
Eigen::VectorXd Scores(const Eigen::MatrixXd& z, double scale);
// The robust spread of the scores of every sample's k nearest neighbours among the inliers.
Eigen::VectorXd LocalSpread(const Eigen::VectorXd& score, const RadiusSearch& search, int k,
                            int threads, const Eigen::VectorXd& inlier);
// LocalSpread where the samples live on MUMPS's ranks; NaN everywhere when the ranks could not
// answer (*error says why).
Eigen::VectorXd LocalSpreadOnRanks(const MarginalLikelihood& likelihood,
                                   const Eigen::VectorXd& score, int k,
                                   const Eigen::VectorXd& inlier, std::string* error);
// Inliers: score <= threshold, but at most max_trimmed_share of the samples out.
Eigen::VectorXd Trim(const Eigen::VectorXd& score, double threshold, double max_trimmed_share);
// Normal scores of groups' squared distances d2 with dof degrees of freedom (flag_scores.cc);
// *scale_io: their rescaling, used as given when positive, else computed and returned.
Eigen::VectorXd GroupScores(const Eigen::VectorXd& d2, const Eigen::VectorXd& dof,
                            const std::vector<bool>& inlier, double* scale_io);
// The robust spread (at least 1) of the group scores z within `below` spreads.
double GroupSpread(const Eigen::VectorXd& z, double below);
// The robust spread of the current inliers' standardised residuals, corrected for the trim at
// `threshold` that made them inliers.
double ResidualSpread(const Eigen::MatrixXd& z, const Eigen::VectorXd& inlier, double threshold);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_OPTIM_FLAG_SCORES_H_
