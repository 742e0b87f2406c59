// The robust fit as a strategy of its own: which hyperparameters to start from (RobustStart, or
// maximum likelihood of the plain GP), which leverage search (the binary flip search or PLM), and
// how the two alternate. It takes a MarginalLikelihood and knows nothing of the facade
// (LeveragedGP), which keeps data checks, centring, conditioning and prediction.
#ifndef LEVGP_OPTIM_ROBUST_FIT_H_
#define LEVGP_OPTIM_ROBUST_FIT_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/binary_leverage_search.h"
#include "levgp/optim/fit_control.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/leverage_optimizer.h"
#include "levgp/optim/penalty.h"
#include "levgp/optim/robust_start.h"

namespace levgp {

/// How PLM is started. g = 1 everywhere is a stationary point of the smooth modulation for every
/// lambda (dM/dg vanishes where all leverages are equal), so every rule breaks that symmetry.
enum class StartRule {
  /// Leave-one-out residuals of the plain GP (all g = 1): g_i = 1 where the standardised residual
  /// |z_i| <= start_threshold, falling as start_threshold / |z_i| beyond. Seeded jitter is added.
  kResidual,
  /// g_i uniform in [1 - start_jitter, 1], seeded: the paper's method with a symmetry break.
  kJitter,
  /// The leverages given to Fit (clipped to [0, 1]), plus seeded jitter.
  kGiven,
};
LEVGP_EXPORT const char* ToString(StartRule rule);
LEVGP_EXPORT bool FromString(const std::string& text, StartRule* rule);

/// How leverages are optimised.
enum class FitMethod {
  /// Binary leverages by exact flip search (BinaryLeverageSearch): the default, because on fields
  /// with outliers it beats the continuous PLM by a wide margin (docs/robust_fit.md). l1 objective
  /// only.
  kBinary,
  /// The paper's proximal linearized minimisation over [0, 1]^n, with any regulariser.
  kProximal,
  /// No leverage search: every leverage stays 1, the plain GP. With hyperparameters.fit its
  /// kernel is the maximum likelihood of the plain GP on all samples (the same HyperparameterFit,
  /// subsample and options as the other methods; robust_start does not apply, since trimming
  /// would make it a robust method). The baseline that compares against the same machinery
  /// without tricks such as a huge lambda.
  kNone,
};
LEVGP_EXPORT const char* ToString(FitMethod method);
LEVGP_EXPORT bool FromString(const std::string& text, FitMethod* method);

/// The leverage search: which optimiser, the objective it minimises and where it starts.
struct LEVGP_EXPORT SearchOptions {
  /// kBinary (default), kProximal, or kNone for the plain GP (leverages fixed at 1).
  FitMethod method = FitMethod::kBinary;
  /// The objective's regulariser and lambda, one for every method (kBinary: l1 only).
  Penalty penalty;
  /// PLM's start (kProximal); kGiven also starts the flip search from the leverages given.
  StartRule start = StartRule::kResidual;
  double start_threshold = 2.0;
  double start_jitter = 1e-3;
  /// With the robust start and kBinary: take its flags as the leverages (false), or refine them by
  /// the flip search (true). With groups the robust start trims whole groups, and the tied flip
  /// search refines its flags, except on the full-scale model (no flip search), where they are the
  /// result. The search optimises the paper's objective, which models the flagged samples as a
  /// second GP of the same kernel; with independent gross errors (spikes, a sensor reading low)
  /// that model pulls errors back into the inliers: on the synthetic battery at 20 % spikes the
  /// search erred 7.4 against 0.13 without it (docs/robust_fit.md). The search keeps the robust
  /// start's kernel (the inliers' own: final_refit, group_reweight); only PLM and the alternation
  /// without a robust start let flagged samples shape the kernel (as the paper's second GP).
  bool refine_robust_start = false;
  /// kBinary: how the flip search runs (noise continuation, ball sweeps, rounds).
  BinaryLeverageSearch::Options flip;
  /// kProximal: how PLM iterates (tolerances, momentum, backtracking).
  LeverageOptimizer::Options proximal;

  bool IsValid(std::string* error) const;
};

/// The kernel's hyperparameters: whether they are fitted, from which start, on how many samples,
/// and how the fits alternate with the leverage search.
struct LEVGP_EXPORT HyperparameterOptions {
  /// Fit hyperparameters too. With robust_start (the default) they come from RobustStart and stay;
  /// otherwise they alternate with the leverage search (hyperparameters at fixed leverage, then
  /// leverages at fixed hyperparameters) until the objective stalls or max_alternations.
  bool fit = false;
  /// The first fit is RobustStart (trimmed maximum likelihood from robust output scales, the noise
  /// consistency-corrected; docs/robust_fit.md), and the binary search starts from its inliers at
  /// its kernel, without further refits: outliers then never choose the hyperparameters. False:
  /// maximum likelihood of the plain GP on all samples, then the alternation of refits (the
  /// behaviour before RobustStart, which masks gross errors and swamps clean data).
  bool robust_start = true;
  /// Every hyperparameter fit's bounds, held hyperparameters, radius cap and tolerances (the robust
  /// start's steps take them too).
  HyperparameterFit::Options fit_options;
  /// Above this many samples every hyperparameter fit (the robust start's steps too) runs on a
  /// seeded random subsample of this size (its leverages restricted to it), the support radius
  /// capped by max_mean_neighbours of all of the data; the leverages are always fitted on all
  /// samples. On all 5,000 samples of a field one RLfD-bin fit took 568 s, most of it in the
  /// alternating hyperparameter fits. 0: always all samples.
  int subsample = kDefaultHyperparameterSubsample;
  int max_alternations = 8;
  double alternation_tolerance = 1e-4;

  bool IsValid(std::string* error) const;
};

/// Where a resumed fit continues: a checkpoint's state (the CLI's --resume sets them, with
/// StartRule::kGiven and the checkpoint's leverages and kernel).
struct LEVGP_EXPORT ResumeOptions {
  /// False: the kernel given is already fitted (a checkpoint's), and the first hyperparameter fit
  /// is skipped.
  bool initial_hyperparameter_fit = true;
  /// The flip search starts at this noise stage (a checkpoint's search_stage; -1 or 0: from the
  /// first). A fit resumed from a checkpoint written inside the first alternation's flip search
  /// then ends with the uninterrupted fit's leverages, bit for bit.
  int search_stage = -1;
};

/// Leverages (and optionally hyperparameters) of a leveraged GP on the data of a
/// MarginalLikelihood.
class LEVGP_EXPORT RobustFit {
 public:
  /// The strategy's settings by concern; what the stages share is the FitControl.
  struct LEVGP_EXPORT Options {
    SearchOptions search;
    /// The robust start's trims, flags and refits (hyperparameters.robust_start). Its fits take
    /// hyperparameters.fit_options and hyperparameters.subsample, and the FitControl's
    /// seed and cancellation.
    RobustStart::Options robust_start;
    HyperparameterOptions hyperparameters;
    ResumeOptions resume;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Summary {
    std::string message = "Fit was not called.";
    /// Stopped by FitControl::should_stop.
    bool cancelled = false;
    int alternations = 0;
    double final_objective = 0.0;
    std::vector<LeverageOptimizer::Summary> optimizer;
    std::vector<BinaryLeverageSearch::Summary> binary;
    std::vector<HyperparameterFit::Summary> hyperparameters;
    /// The robust start, when it ran (robust.steps > 0 or robust.success).
    RobustStart::Summary robust;
  };

  explicit RobustFit(const Options& options, const FitControl& control = FitControl())
      : options_(options), control_(control) {}

  /// Fits on the data of *likelihood from *kernel (its current kernel; left in both on return) and
  /// `initial_leverage` (used by StartRule::kGiven; empty otherwise). likelihood_options builds the
  /// likelihoods of subsamples. `groups`: one id (>= 0) per sample, the samples of a group sharing
  /// one leverage (RobustStart::Fit, BinaryLeverageSearch::Search), or empty. *leverage receives n
  /// leverages. Returns false (summary->message) on numerical failure or cancellation.
  bool Fit(MarginalLikelihood* likelihood, const LikelihoodOptions& likelihood_options,
           const std::vector<int>& groups, const Eigen::VectorXd& initial_leverage, Kernel* kernel,
           Eigen::VectorXd* leverage, Summary* summary);

 private:
  Eigen::VectorXd StartingLeverage(const Eigen::VectorXd& initial_leverage);
  bool FitBinary(Summary* summary, const Eigen::VectorXd& start, bool robust);
  bool FitProximal(Summary* summary, const Eigen::VectorXd& initial_leverage);
  bool FitRobustStart(Summary* summary, Eigen::VectorXd* inliers);
  /// FitMethod::kNone: leverages 1, the kernel fitted at them when asked; sets *kernel and
  /// *leverage.
  bool FitPlain(Summary* summary, Kernel* kernel, Eigen::VectorXd* leverage);
  /// Fits kernel_ at `leverage` (on the subsample above hyperparameters.subsample) and sets it in
  /// likelihood_.
  bool FitHyperparameters(const Eigen::VectorXd& leverage, HyperparameterFit::Summary* summary);
  /// One refit of an alternation at `leverage`: recorded in *summary, checkpointed; false on
  /// failure or cancellation.
  bool Refit(const Eigen::VectorXd& leverage, Summary* summary);

  Options options_;
  FitControl control_;
  std::vector<int> groups_;
  MarginalLikelihood* likelihood_ = nullptr;
  LikelihoodOptions likelihood_options_;
  Kernel kernel_ = Kernel::SquaredExponential(1.0, 1.0, 1.0);
  Eigen::VectorXd leverage_;
  std::vector<int> hyper_subsample_;  ///< Samples of the subsampled hyperparameter fits (sorted).
};

/// PLM's starting leverages by search.start (StartRule): for kResidual from `residual_scores`
/// (one standardised leave-one-out score per sample; empty: ones), for kGiven from
/// `initial_leverage`, then the jitter seeded by `seed`. n values in [0, 1].
LEVGP_EXPORT Eigen::VectorXd StartingLeverage(const SearchOptions& search, std::uint64_t seed,
                                              const Eigen::VectorXd& residual_scores,
                                              const Eigen::VectorXd& initial_leverage, int n);

/// Leave-one-out standardised residuals of a GP with the given leverages: z_i = alpha_i /
/// sqrt(Kinv_ii) per output (n x m), from one factorisation (Rasmussen & Williams Eq. 5.12).
LEVGP_EXPORT bool LeaveOneOutResiduals(MarginalLikelihood* likelihood,
                                       const Eigen::VectorXd& leverage,
                                       Eigen::MatrixXd* standardized, std::string* error);

}  // namespace levgp

#endif  // LEVGP_OPTIM_ROBUST_FIT_H_
