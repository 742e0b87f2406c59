// Kernel hyperparameters that outliers cannot move, and the first guess of which samples are bad.
//
// Maximum likelihood on all samples lets gross errors set the hyperparameters: a few huge values
// make the signal variance large enough to call them "signal" (masking), and a refit on the samples
// that survive a trim shrinks the noise, which flags more (swamping). RobustStart replaces both by
// a trimmed maximum likelihood computed by concentration steps, as least trimmed squares and the
// minimum covariance determinant are:
//   1. start from robust scales of the outputs (g2 from the MAD, never var(y));
//   2. standardise every sample's residual from the current inliers S (leave-one-out inside S, the
//      ordinary predictive outside), and rescale those by their own robust spread, so that a
//      wrong kernel cannot hide an outlier (a 50x residual stays 50x its neighbours');
//   3. S = samples within trim_threshold robust standard deviations; fit the hyperparameters by
//      maximum likelihood on S alone (flagged samples play no part, not even as a second GP);
//   4. repeat 2-3 until S stops changing, then divide the noise variance by the variance a
//      standard normal keeps after trimming at the threshold (the consistency correction).
#ifndef LEVGP_OPTIM_ROBUST_START_H_
#define LEVGP_OPTIM_ROBUST_START_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/clean_tail.h"
#include "levgp/optim/fit_control.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/inlier_residuals.h"
#include "levgp/optim/vecchia_fit.h"

namespace levgp {

/// 1.4826 x the median absolute deviation from the median: a normal standard deviation that up to
/// half of the values cannot move. Falls back to the standard deviation when more than half of the
/// values are equal, and to 1 when that is zero too (or for fewer than two values).
LEVGP_EXPORT double RobustStandardDeviation(const Eigen::VectorXd& values);

/// E[z^2 | |z| <= c] for a standard normal z: the share of the variance that trimming at c keeps,
/// 1 - 2 c phi(c) / (2 Phi(c) - 1). The consistency factor of a trimmed variance estimate.
LEVGP_EXPORT double TrimmedNormalVariance(double threshold);

/// The lambda of BinaryLeverageSearch at which a clean sample is flagged with probability at most
/// `rate` when the hyperparameters are right: half the (1 - rate) quantile of chi-square with one
/// degree of freedom. (A flip pays lambda when z^2 exceeds 2 lambda plus the log ratio of the two
/// blocks' predictive variances, which is never negative for a sample of the inliers, so the
/// false-alarm rate is at most rate.)
LEVGP_EXPORT double LambdaForFalseAlarmRate(double rate);

/// Trimmed maximum likelihood by concentration steps (see the top of this file).
class LEVGP_EXPORT RobustStart {
 public:
  struct LEVGP_EXPORT Options {
    /// Samples beyond this many robust standard deviations are left out of the hyperparameter
    /// fit. 2.5 keeps 98.8 % of normal residuals (so the estimate loses little efficiency) and
    /// removes anything gross; the noise is then corrected by TrimmedNormalVariance(2.5) = 0.911.
    double trim_threshold = 2.5;
    /// The returned labels (*inlier) flag samples beyond this many robust standard deviations of
    /// the final kernel's residuals: kFlagThreshold, the clean-tail law's 1e-3 quantile (a
    /// Student-t of 8 degrees of freedom; CleanTailFlagThreshold). The normal law's 1e-4 quantile
    /// (3.89, the default before 24 December 2026) flagged 1.0-3.4 % of clean Jura, Meuse and
    /// Walker samples (docs/robust_fit.md). Between trim_threshold and this a sample is left out
    /// of the hyperparameter fit but kept. Single samples only; groups: group_flag_threshold.
    double flag_threshold = kFlagThreshold;
    /// With groups: the flags' threshold on the groups' normal scores, measured against the
    /// scores' own robust spread (GroupSpread), which calibrates them for heavier tails than
    /// chi-square already.
    double group_flag_threshold = kGroupFlagThreshold;
    /// Besides its leave-one-out residual, every sample is scored by its residual with its this
    /// many nearest inliers left out as well (BlockResidualsFromInliers), and the larger score
    /// counts: a cluster of errors (a sensor group miscalibrated together) predicts itself under
    /// leave-one-out. 20 covers clusters of 5-20 samples. 0: leave-one-out only.
    int block_neighbours = 20;
    /// The flags (not the steps' trims) measure every score against the larger of the global
    /// spread and a local one: the median leave-one-out score of the sample's this many nearest
    /// inliers over that of a standard normal (0.674). Real fields are heteroscedastic (large
    /// values vary more: the proportional effect), and one global spread flags their busy regions
    /// wholesale (clean Walker Lake, 7,800 samples: 716 flagged with the global spread, 200 with
    /// this one). Leave-one-out scores, because a cluster of errors predicts itself under
    /// leave-one-out and so cannot raise its neighbourhood's spread; 100 keeps a cluster of 20
    /// (block_neighbours) a minority. 0: the global spread only.
    int local_scale_neighbours = 100;
    /// Concentration steps (each one hyperparameter fit); they usually settle in 2-4.
    int max_steps = 6;
    /// The steps stop when a step would change the inliers of at most this share of the samples
    /// (at least one sample): samples at the threshold otherwise flip in and out at every step
    /// (808 stations: 25, 24, 28, 25 trimmed in steps 3-6) without moving the kernel.
    double settled_share = 0.01;
    /// Never trim more than this share of the samples (the most extreme are trimmed first).
    double max_trimmed_share = 0.4;
    /// Divide the fitted noise variance by TrimmedNormalVariance(threshold): without it the trimmed
    /// noise estimate is biased low, and a lower noise flags more (swamping).
    bool correct_noise = true;
    /// Above the subsample's size (the constructor's) on the sparse path (compact kernel, CHOLMOD
    /// or MUMPS) without groups: the steps run on every sample instead, by the nearest-neighbour
    /// likelihood (VecchiaFit with LikelihoodOptions::vecchia, the radius capped as the sparse fits
    /// cap it), and its flags and kernel are the start's. A subsample's spacing hides the short
    /// range: on the 10^6 spike field (docs/scale_out.md) the subsampled steps fitted w2 = 0.00106
    /// for a true 0.0025 and flagged at precision 0.901; on every sample w2 = 0.00152 (the capped
    /// Wendland kernel's own) and precision 0.9927, recall 1.000 both. False: the subsampled
    /// steps, then the labels on all samples.
    bool on_every_sample = true;
    /// After the flags: the kernel refitted by maximum likelihood on the unflagged samples alone
    /// (exact up to `subsample` of them, above by the nearest-neighbour likelihood on every one;
    /// no noise correction), the flags recomputed under it, and again
    /// while a flag changes (at most 3 refits, the last on the last flags), so that the final
    /// kernel is the inliers' own: the steps' kernel saw only the samples within trim_threshold,
    /// its noise corrected as if the residuals were normal. On the nearest-neighbour every-sample
    /// steps it is VecchiaFit's final_refit. With groups, group_reweight is the refit on the
    /// groups within the flags (and the tied flip search keeps that kernel). False: the steps'
    /// kernel stays.
    bool final_refit = true;
    /// Relative change of -L at which a step's fit stops (Ceres' function_tolerance; the larger of
    /// this and hyperparameter_fit's is used). Each step only decides which samples to trim, and
    /// -L is in the thousands: 1e-6 is a few thousandths of a nat, and takes a third of the
    /// LBFGS iterations of 1e-9.
    double step_function_tolerance = 1e-6;
    /// Other kernels (their type and smoothness count; hyperparameters are refitted, ARD scales
    /// taken from the start) compared with the start's kernel once the steps settle: each is
    /// fitted on the same inliers, the one of largest likelihood is kept, and when it is not the
    /// start's the steps run again with it. Empty (the default): the start's kernel only.
    /// `levgp fit --kernel auto` compares SE with the Matern kernels (nu = 1/2, 3/2, 5/2): the SE
    /// kernel is too smooth for rough real fields (Walker Lake: docs/experiments.md).
    std::vector<Kernel> kernel_candidates;
    /// With groups: once the steps settle, refit the kernel on every group within flag_threshold
    /// (the reweighting step of trimmed estimators), and flag from those groups at that kernel.
    bool group_reweight = true;
    /// Inliers the groups' predictive conditions on (GroupResidualsFromInliers' max_given).
    int group_given = 150;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Summary {
    bool success = false;
    std::string message = "RobustStart was not called.";
    bool cancelled = false;
    int steps = 0;
    int samples = 0;                ///< Samples the steps ran on (the subsample, or all).
    int flagged = 0;                ///< Samples flagged in *inlier (on all samples).
    double noise_correction = 1.0;  ///< The factor the noise variance was multiplied by.
    /// Options::final_refit: the refits on the final inliers, and the flags each recomputation
    /// after one changed (one entry per recomputation; the last is 0 when they settled).
    int final_refits = 0;
    std::vector<int> final_changed;
    /// The flags' threshold and the clean law it assumes.
    std::string flag_rule;
    /// Per sample (n): its residual from the final inliers in robust standard deviations (root mean
    /// square over outputs), the score compared with flag_threshold; larger is more suspect. With
    /// groups, its group's normal score.
    Eigen::VectorXd scores;
    double seconds = 0.0;
    std::vector<HyperparameterFit::Summary> fits;
    std::vector<int> trimmed_per_step;
    /// With kernel_candidates: every compared kernel's Name() and its log marginal likelihood on
    /// the same inliers (the start's first), and the one kept.
    std::vector<std::pair<std::string, double>> kernel_likelihoods;
    std::string kernel_chosen;
    /// Whether the steps ran on every sample by the nearest-neighbour likelihood
    /// (Options::on_every_sample), and then that fit's record.
    bool on_every_sample = false;
    VecchiaFit::Summary vecchia;
    std::string BriefReport() const;
  };

  RobustStart();
  explicit RobustStart(const Options& options);
  /// `fits`: the steps' hyperparameter fits (bounds, held hyperparameters, radius cap,
  /// tolerances). Above `subsample` samples the concentration steps run on a seeded random
  /// subsample of that size, and the labels are then computed on all samples at the fitted kernel
  /// (0: all samples). `control`: the seed of the subsample, the cancellation (polled between
  /// steps and inside the fits; Summary::cancelled) and the callback, whose OnProgress hears every
  /// step (FitProgress::Stage::kRobustStart). The steps' flags are never checkpoints: a fit
  /// resumed from one would take them as final.
  RobustStart(const Options& options, const HyperparameterFit::Options& fits, int subsample,
              const FitControl& control);

  /// Runs on the samples and outputs (already centred) of *likelihood, building its own likelihoods
  /// of the inlier subsets with `options` (solver, threads) and the likelihood's modulation.
  /// *kernel: the start on entry (its signal and noise variances, unless held fixed by
  /// hyperparameter_fit.fixed, are replaced by robust scales of the outputs), the robust kernel on
  /// return, also set in *likelihood. *inlier: 0 for the samples beyond flag_threshold at the
  /// robust kernel, 1 for the others (n entries): binary leverages, and the natural start of a
  /// binary leverage search. Returns false (with
  /// summary->message) on numerical failure or cancellation; never throws.
  ///
  /// `groups`: samples that are good or bad together (the samples of one demonstrated
  /// trajectory): one non-negative id per sample, or empty. With groups the steps trim, and the
  /// labels flag, whole groups by GroupResidualsFromInliers: the distance of a group from its
  /// predictive given the inliers outside it, rescaled by its median over the inlier groups and
  /// turned into a normal score (Wilson-Hilferty), one-sided, against the same thresholds; the
  /// flags measure it against the scores' own robust spread (clean trajectories have heavier
  /// tails than chi-square). The subsample is of whole groups; after the steps the kernel is
  /// refitted on every group within flag_threshold (group_reweight), and concentration passes on
  /// all samples at that kernel settle the inliers; one more pass at the flags' rule chooses the
  /// groups the final scores condition on, measured against the strict passes' calibration
  /// (docs/experiments.md, "The final pass"). Block residuals and the local spread are not used
  /// (the group is its own block), and the noise is not corrected (trimming whole groups does not
  /// cut the tails of every group's residuals). docs/experiments.md, "Trajectories as units".
  bool Fit(MarginalLikelihood* likelihood, const LikelihoodOptions& options, Kernel* kernel,
           Eigen::VectorXd* inlier, Summary* summary, const std::vector<int>& groups = {}) const;

 private:
  /// The steps on every sample (Options::on_every_sample) from `start`.
  bool FitOnEverySample(MarginalLikelihood* likelihood, const LikelihoodOptions& options,
                        Kernel start, Kernel* kernel, Eigen::VectorXd* inlier,
                        Summary* summary) const;

  Options options_;
  HyperparameterFit::Options fits_;
  int subsample_;
  FitControl control_;
};

/// VecchiaFit's options for the steps RobustStart's options describe (flag rule, local spread,
/// steps, kernel candidates), with the fit's hyperparameter options, seed, cancellation and
/// progress and the likelihood's neighbours and threads: the nearest-neighbour model's fit and
/// the compact path's every-sample start read them alike.
LEVGP_EXPORT VecchiaFit::Options VecchiaStepOptions(const RobustStart::Options& robust,
                                                    const HyperparameterFit::Options& hyper,
                                                    const FitControl& control,
                                                    const LikelihoodOptions& likelihood);

}  // namespace levgp

#endif  // LEVGP_OPTIM_ROBUST_START_H_
