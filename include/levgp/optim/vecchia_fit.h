// The robust fit of the nearest-neighbour (Vecchia) leveraged GP, every step on every sample:
//   1. the hyperparameters by maximum Vecchia likelihood (Ceres) on the current trimmed set T
//      alone, the noise corrected for the trimming (TrimmedNormalVariance);
//   2. every sample's leave-one-out residual, kriged from its nearest samples of T under that
//      kernel, standardised by its predictive sd: z_i = (y_i - mu_i) / sqrt(var_i + w2);
//   3. T = the samples with z_i within trim_threshold robust sds (the larger of 1.4826 MAD of T's z
//      and a local spread), the inliers S those within flag_threshold;
// repeated until T stops changing (concentration steps, as least trimmed squares'). Then the
// kernel is refitted on S, the inliers' own maximum likelihood, and the flags recomputed under it
// (final_refit). At binary
// leverages the flagged samples (g = 0) are a GP of their own, independent of the inliers', so the
// inliers' model is exactly the GP on S: flagged samples shape neither the kernel nor the
// predictions (the lesson of the real handwriting and satellite data).
#ifndef LEVGP_OPTIM_VECCHIA_FIT_H_
#define LEVGP_OPTIM_VECCHIA_FIT_H_

#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/optim/clean_tail.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {

class LEVGP_EXPORT VecchiaFit {
 public:
  struct LEVGP_EXPORT Options {
    /// The likelihood's neighbours, ordering and threads.
    VecchiaOptions vecchia;
    /// Inliers each leave-one-out residual (and each blocked cross-validation prediction) is
    /// kriged from. On the bundled 200-sensor example 15 flagged 13 of its 30 outliers (the steps
    /// never settled) and 60 flagged 19 at precision 0.95; on Walker Lake 60 flagged 0.81 % of the
    /// clean cells against 0.87 % at 15, for RMSE 114.7 against 115.1, in 25 s against 18 s.
    int residual_neighbours = 60;
    bool fit_hyperparameters = true;
    HyperparameterFit::Options hyperparameter_fit;
    /// False: no flags (every leverage 1), the plain nearest-neighbour GP.
    bool robust = true;
    /// Samples beyond this many robust sds are left out of the steps' hyperparameter fits (and do
    /// not condition the residuals), but not flagged, so that an error of a few noise sds masked
    /// in a fit that keeps it can be seen. Real fields pay for it in false flags: on Walker Lake's
    /// 55,050 clean cells 2.5 (RobustStart's rule) flagged 1.5 %, 3.0 flagged 1.2 % and 3.89 (no
    /// band: the steps fit the inliers) 0.8 %; with 10 % of the cells lowered by 0.3-1.5 sd the
    /// recall was 0.44, 0.38 and 0.28, the gap RMSE 117.0, 116.8 and 116.7 against 115.0 clean
    /// (docs/sparse_accuracy.md).
    double trim_threshold = 3.89;
    /// Divide the steps' fitted noise by TrimmedNormalVariance(trim_threshold): a trimmed fit
    /// underestimates it, and a smaller noise flags more.
    bool correct_noise = true;
    /// After the steps: the kernel refitted on the final inliers S alone (every unflagged sample)
    /// and the flags recomputed under it, again while they change (at most twice), then a last
    /// refit on the last flags. False: the steps' trimmed, corrected kernel stays.
    bool final_refit = true;
    /// In robust standard deviations of the inliers' standardised residuals: the clean-tail law's
    /// (kFlagThreshold, RobustStart's rule).
    double flag_threshold = kFlagThreshold;
    /// With groups: a group is flagged beyond this normal score (the normal law's two-sided 1e-4
    /// quantile, of its chi-square distance; RobustStart's group_flag_threshold).
    double group_flag_threshold = kGroupFlagThreshold;
    /// Each flag measures z against the larger of the inliers' global spread and a local one: the
    /// median z of the sample's this many nearest inliers over that of |N(0, 1)| (0.674). Real
    /// fields are heteroscedastic (large values vary more), and a global spread flags their busy
    /// regions wholesale (RobustStart's local_scale_neighbours, the same rule). 0: global only.
    int local_scale_neighbours = 100;
    /// The steps stop once a step changes the flags of at most this share of the samples: samples
    /// at the threshold otherwise flip in and out without moving the kernel.
    double settled_share = 0.002;
    /// Concentration steps at most; each refits the hyperparameters.
    int max_rounds = 6;
    /// Relative change of -L at which the steps' and the candidates' fits stop (the larger of this
    /// and hyperparameter_fit's); the final refit on the inliers uses hyperparameter_fit's own.
    /// The steps only decide the flags, and -L is in the 10^4-10^6 there (RobustStart's rule).
    double step_function_tolerance = 1e-6;
    /// Other kernels (type and smoothness count; hyperparameters refitted on the inliers from the
    /// chosen kernel's) compared with the start's once its flags settle, by blocked
    /// cross-validation: the likelihood is dominated by each sample's nearest neighbours, and on a
    /// real satellite image the likeliest kernel predicted the cloud gaps worst. The best kernel's
    /// flags are then settled again. Empty: the start's kernel only.
    std::vector<Kernel> kernel_candidates;
    /// Blocked cross-validation: this many cubes, each of side block_side times the diameter of
    /// the (scaled) inputs, centred on seeded inliers; the inliers inside are predicted from the
    /// inliers outside, and the kernel of least mean CRPS wins.
    int cv_blocks = 24;
    double block_side = 0.08;
    std::uint64_t seed = 1;
    /// Polled between steps and inside every likelihood evaluation.
    std::function<bool()> should_stop;
    /// Called before every hyperparameter fit (the steps', the candidates', the final refits') with
    /// its number from 0, the samples its fit leaves out, and the seconds since Fit began
    /// (FitProgress::Stage::kRobustStart through a FitCallback). May be empty.
    std::function<void(int step, int trimmed, double seconds)> progress;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Round {
    int flagged = 0;                       ///< Samples outside S after the round.
    int changed = 0;                       ///< Samples whose flag the round changed.
    double log_marginal_likelihood = 0.0;  ///< Vecchia L of S under the round's kernel.
    double residual_scale = 0.0;           ///< 1.4826 MAD of the inliers' z.
  };

  /// One kernel of the blocked cross-validation.
  struct LEVGP_EXPORT KernelScore {
    std::string name;
    double log_marginal_likelihood = 0.0;  ///< Vecchia L of the inliers.
    double crps = 0.0;                     ///< Mean CRPS of the held-out blocks (output units).
    double rmse = 0.0;
  };

  struct LEVGP_EXPORT Summary {
    bool success = false;
    std::string message = "Fit was not called.";
    bool cancelled = false;
    std::vector<Round> rounds;
    std::vector<HyperparameterFit::Summary> hyperparameters;
    int flagged = 0;
    /// Without groups, per sample: its leave-one-out z over the robust spread it was flagged
    /// against (the larger of the global and the local), at the last flags; a flag is a score
    /// beyond flag_threshold. Empty with groups.
    Eigen::VectorXd scores;
    /// Whether the steps settled (false: max_rounds ended them).
    bool converged = false;
    /// Refits on the final inliers whose flags were recomputed (final_refit; at most 2, then one
    /// last refit on the last flags, so that the kernel is always the inliers' own).
    int final_refits = 0;
    double final_log_marginal_likelihood = 0.0;  ///< Vecchia L of the inliers, final kernel.
    /// With kernel_candidates: every compared kernel, the start's first; and the blocks' size.
    std::vector<KernelScore> kernel_scores;
    int cv_held_out = 0;
    double seconds = 0.0;
    std::string BriefReport() const;

   private:
    friend class VecchiaFit;
    std::chrono::steady_clock::time_point started;  ///< Options::progress's clock.
  };

  VecchiaFit() = default;
  explicit VecchiaFit(const Options& options) : options_(options) {}

  /// inputs n x d, outputs n x m (centred). *kernel: the start in, the inliers' kernel out;
  /// *leverage: n values in {0, 1}. `groups` (empty, or one non-negative id per sample): samples
  /// that are good or bad together (a demonstration): each residual is then kriged with its whole
  /// group left out (a trajectory would otherwise predict itself), and a group is flagged or kept
  /// whole, by the sum of its squared standardised residuals against the chi-square quantile of
  /// the samples' tail (flag_threshold's two-sided normal tail; Wilson-Hilferty). False
  /// (summary->message) on invalid input or numerical failure.
  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Modulation modulation,
           Kernel* kernel, Eigen::VectorXd* leverage, Summary* summary,
           const std::vector<int>& groups = {}) const;

 private:
  /// Concentration steps from *kernel and *trimmed, the set its fits see (both updated), and the
  /// flags of the last step (*inlier).
  bool Rounds(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Modulation modulation,
              const std::vector<int>& groups, Kernel* kernel, std::vector<char>* trimmed,
              std::vector<char>* inlier, Summary* summary) const;
  /// The flags (and trimmed set) of every sample under `kernel`, its residuals conditioned on
  /// `conditioning`; returns the record of the step.
  bool Flag(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Modulation modulation,
            const std::vector<int>& groups, const Kernel& kernel,
            const std::vector<char>& conditioning, std::vector<char>* trimmed,
            std::vector<char>* inlier, Round* record, Summary* summary) const;
  /// `step`: a step's or a candidate's fit (step_function_tolerance), not the final one.
  bool FitOnInliers(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                    Modulation modulation, const std::vector<char>& inlier, bool step,
                    Kernel* kernel, double* log_marginal_likelihood, Summary* summary) const;
  Options options_;
};

/// The held-out samples of blocked cross-validation: inliers inside `blocks` cubes of side
/// `side` x the diameter of the scaled inputs, centred on seeded inliers. One flag per sample.
LEVGP_EXPORT std::vector<char> CrossValidationBlocks(const Eigen::MatrixXd& scaled_inputs,
                                                     const std::vector<char>& inlier, int blocks,
                                                     double side, std::uint64_t seed);

/// Mean CRPS (and RMSE) of the held-out inliers predicted from the other inliers under `kernel`
/// (VecchiaPredictor with `neighbours`), Gaussian predictive N(mean, var + w2).
LEVGP_EXPORT bool BlockedScore(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                               const std::vector<char>& inlier, const std::vector<char>& held_out,
                               const Kernel& kernel, Modulation modulation, int neighbours,
                               int threads, double* crps, double* rmse, std::string* error);

/// Standardised leave-one-out residuals of every sample under `kernel`, each kriged from its
/// `neighbours` nearest samples with inlier[j] true (itself excluded): n values,
/// sqrt(mean_o z_io^2) for m outputs; with `groups` (one id per sample) its whole group left out.
/// False (with *error) on a numerical failure.
LEVGP_EXPORT bool NeighbourResiduals(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                     const std::vector<char>& inlier, const Kernel& kernel,
                                     Modulation modulation, int neighbours, int threads,
                                     Eigen::VectorXd* z, std::string* error,
                                     const std::vector<int>& groups = {});

/// The upper quantile of a chi-square law with `dof` degrees of freedom whose tail is that of a
/// standard normal beyond +-`threshold` (two-sided), by the Wilson-Hilferty approximation.
LEVGP_EXPORT double ChiSquareTailQuantile(double dof, double threshold);

}  // namespace levgp

#endif  // LEVGP_OPTIM_VECCHIA_FIT_H_
