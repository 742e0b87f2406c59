// What every hyperparameter fit on a subsample needs (RobustStart's concentration steps and
// RobustFit's refits): the same kind of seeded sample of rows, and a radius cap taken from all of
// the data.
#ifndef LEVGP_SRC_OPTIM_SUBSAMPLE_H_
#define LEVGP_SRC_OPTIM_SUBSAMPLE_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace internal {

/// `size` distinct rows of 0..n-1, drawn by a shuffle seeded with `seed`, sorted.
std::vector<int> SeededSubsample(int n, int size, std::uint64_t seed);

/// The rows on which a fit of `seed` refits hyperparameters: SeededSubsample on a stream of its
/// own, so that the leverage methods and the plain GP of one seed see the same subsample.
std::vector<int> HyperparameterSubsample(int n, int size, std::uint64_t seed);

/// Fewest neighbours per point, within the largest radius the fit may reach, that a random
/// subsample must keep for a compact kernel's fit to tell the signal from the noise. Measured, a
/// random subsample collapsed the noise variance: at 3 neighbours (2,000 of 10^5 samples, a cap
/// of 150) to 7e-9 for a true 0.0025, flagging 2,400 clean samples of 10^5; at 7.5 (300 of 6,000)
/// to 2.4e-8 for 0.01; at 15 (2,000 of 20,000; docs/robust_fit.md) to 2.9e-4 for 0.01, flagging
/// 16.7 % of the clean samples.
inline constexpr double kMinSubsampleNeighbours = 30.0;

/// The rows a fit of a `kernel` on `size` of the samples of `likelihood` uses: SeededSubsample
/// while a random subsample keeps kMinSubsampleNeighbours (or the kernel is global); otherwise
/// DensityPreservingSubsample, whose points have the neighbours they have among all samples.
/// `max_mean_neighbours` is the fit's neighbour cap (HyperparameterFit::Options).
std::vector<int> SubsampleFor(const MarginalLikelihood& likelihood, const Kernel& kernel, int size,
                              double max_mean_neighbours, std::uint64_t seed);

/// `size` rows (about; fewer only when n is) in a few spatial windows: the nearest samples, in the
/// kernel's scaled inputs, of `windows` seeded random centres, sorted. Inside a window the density
/// is that of all samples, so a compact kernel sees the neighbours it will have on all of them.
/// Where the samples live on the MPI ranks the centres' nearest are found there
/// (GatherRankRows, NearestSamples).
std::vector<int> DensityPreservingSubsample(const MarginalLikelihood& likelihood,
                                            const Kernel& kernel, int size, int windows,
                                            std::uint64_t seed);

/// Whole groups (one id per sample in `groups`) drawn by a shuffle seeded with `seed` until they
/// hold at least `size` samples: their rows, sorted. A subsample of single samples would cut every
/// trajectory apart, and a group can only be judged whole.
std::vector<int> SeededGroupSubsample(const std::vector<int>& groups, int size, std::uint64_t seed);

/// The samples of each group (ids compacted in increasing order), each list increasing.
std::vector<std::vector<int>> GroupMembers(const std::vector<int>& groups);

/// Rows `rows` of m.
Eigen::MatrixXd SelectRows(const Eigen::MatrixXd& m, const std::vector<int>& rows);

/// The inputs and outputs (centred, as the likelihood holds them) of the samples `rows`
/// (increasing) of `likelihood`: selected here, or gathered from the ranks when the samples live
/// there (GatherRankRows).
void LikelihoodRows(const MarginalLikelihood& likelihood, const std::vector<int>& rows,
                    Eigen::MatrixXd* inputs, Eigen::MatrixXd* outputs);

/// The radius a subsample likes holds n / size times more samples on all of the data: with the
/// default bounds (no max_support_radius yet) and a neighbour cap, caps a compact kernel's radius
/// by the neighbours it has among all samples of `likelihood`, wherever they live (never below
/// the kernel's current radius).
void CapRadiusByAllSamples(const MarginalLikelihood& likelihood, const Kernel& kernel,
                           HyperparameterFit::Options* options);

/// Fits a kernel (from *kernel) at `leverage` by the exact GP on the samples `rows` of
/// `likelihood` (dense when `likelihood` is full-scale, whose hyperparameter gradient does not
/// exist), then sets it in `likelihood`. `options` gets its radius cap from all samples;
/// likelihood_options are those `likelihood` was made with. summary->message names the subsample.
bool FitHyperparametersOnRows(MarginalLikelihood* likelihood,
                              const LikelihoodOptions& likelihood_options,
                              const std::vector<int>& rows, const Eigen::VectorXd& leverage,
                              HyperparameterFit::Options options, Kernel* kernel,
                              HyperparameterFit::Summary* summary);

/// Fits a kernel (from *kernel) by maximum likelihood on the samples of `likelihood` with
/// leverage > 0.5 alone, the others playing no part: the exact GP on them (dense when `likelihood`
/// is full-scale) while they are at most `exact_up_to` (0: always), else the nearest-neighbour
/// likelihood on every one of them (likelihood_options.vecchia), which a subsample would not
/// be: a subsample of trajectories keeps a few of them, of a field its long range only. The radius
/// is capped from all samples; the kernel is then set in `likelihood`.
bool FitOnInliers(MarginalLikelihood* likelihood, const LikelihoodOptions& likelihood_options,
                  const Eigen::VectorXd& leverage, int exact_up_to,
                  HyperparameterFit::Options options, Kernel* kernel,
                  HyperparameterFit::Summary* summary);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_OPTIM_SUBSAMPLE_H_
