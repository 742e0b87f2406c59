// Leverage selection on the vertices of the box: g in {0, 1}^n, minimising
//   F(g) = -L(g) + lambda #{i : g_i = 0},
// which is the l1 objective of the paper (Eqs. 9-10) restricted to binary leverages.
//
// Why: on the continuous box the objective lets every sample mix the two fields of
// cos(pi/2 (g_i - g_j)) = c_i c_j + s_i s_j, and a converged PLM reconstructs a field with outliers
// worse than the plain GP (docs/robust_fit.md has the figures). At binary g the kernel matrix is
// block diagonal (M(0, 1) = 0): the inliers S (g = 1) and the flagged samples O (g = 0) are two
// independent GPs with one kernel, and the gain of flipping sample k is exact and cheap:
//   dL_k = log p(y_k | other block) - log p(y_k | own block without k)
// (own block: leave-one-out predictive from K^-1; other block: the ordinary predictive).
// The search flips the best samples in batches of non-interacting ones, verifies every batch on the
// exact objective, and runs a continuation in the noise variance (from a large value down to the
// kernel's) so that early decisions are made on a smooth landscape.
//
// Tied leverages (the groups of Search): all samples of a group (e.g. one demonstration) share one
// binary leverage and flip together. The gain of moving a set T to the other block is exact as
// well:
//   dL_T = log p(y_T | other block) - log p(y_T | own block without T)
// with the block leave-T-out predictive from (K^-1)_TT and the joint |T| x |T| predictive from the
// other block; SetFlipGains computes it for any set, also one with members in both blocks (then
// every member's label is inverted), which is how the ball inversion scores all its balls from one
// factorisation.
#ifndef LEVGP_OPTIM_BINARY_LEVERAGE_SEARCH_H_
#define LEVGP_OPTIM_BINARY_LEVERAGE_SEARCH_H_

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/penalty.h"

namespace levgp {

/// Where a flip search continues from (BinaryLeverageSearch::Search): a resume, or the next
/// alternation with the hyperparameters.
struct LEVGP_EXPORT FlipContinuation {
  /// Start at this noise stage (an on_round stage) from the leverages given, instead of stage 0.
  /// The rounds that follow depend on the leverages and the stage alone, so a search resumed from
  /// an on_round state ends where the uninterrupted one ends.
  int first_stage = 0;
  /// When positive, the continuation starts at this noise variance instead (when alternating with
  /// hyperparameters: from the previous noise to the new one).
  double start_noise = 0.0;
};

/// Binary leverages g in {0, 1}^n minimising -L(g) + lambda #{g_i = 0} (Eqs. 9-10 on the vertices).
class LEVGP_EXPORT BinaryLeverageSearch {
 public:
  /// How the search runs; lambda (the log-likelihood a sample must gain to be flagged, g = 0) and
  /// the groups are given with them.
  struct LEVGP_EXPORT Options {
    /// Noise continuation: noise_stages geometric stages from max(initial_noise_share var(y), w2)
    /// down to the kernel's w2. 1 disables the continuation.
    int noise_stages = 6;
    double initial_noise_share = 0.5;
    /// Samples whose base covariance exceeds this share of the geometric mean of their variances
    /// are never flipped in the same batch (their flip gains interact).
    double interaction_threshold = 1e-3;
    /// Ball inversion after the continuation: invert all labels in a small ball around a sample
    /// (widened to whole groups) when that lowers F (catches clusters of outliers that vouch for
    /// each other), up to max_ball_sweeps accepted moves. Each sweep scores every ball exactly from
    /// one factorisation (dense: one K^-1 and O(|ball|^2 n) per ball; sparse: 2 |ball| solves per
    /// ball) and evaluates only the best; it runs only for n <= max_ball_samples.
    int max_ball_sweeps = 20;
    int max_ball_samples = 1000;
    /// Flip rounds per noise stage (each round is one factorisation and one batch of flips).
    int max_rounds = 1000;
    /// Called after every round with the stage, round, objective and number of flagged samples.
    std::function<void(int stage, int round, double objective, int flagged, double seconds)>
        progress;
    /// Polled before every round; returning true stops the search (Summary::cancelled, success
    /// false). Must be cheap and must not throw. May be empty.
    std::function<bool()> should_stop;
    /// Called after every accepted round with the current binary leverages and the noise stage
    /// it belongs to (for checkpoints).
    std::function<void(const Eigen::VectorXd& leverage, int stage)> on_round;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Summary {
    bool success = false;
    std::string message = "Search was not called.";
    int rounds = 0;
    int flips = 0;
    int rejected_batches = 0;  ///< Batches that did not lower F and fell back to a single flip.
    int ball_moves = 0;        ///< Accepted ball inversions.
    int units = 0;             ///< Groups searched (Search's groups); 0 for single samples.
    double initial_objective = 0.0;
    double final_objective = 0.0;
    double final_log_marginal_likelihood = 0.0;
    int flagged = 0;
    /// Stopped by Options::should_stop (then success is false and *leverage is the last round's).
    bool cancelled = false;
    double seconds = 0.0;
    std::vector<double> objective_trace;  ///< F after every round.
    std::string BriefReport() const;
  };

  /// lambda kDefaultLambda (penalty.h), default options.
  BinaryLeverageSearch();
  explicit BinaryLeverageSearch(double lambda);
  BinaryLeverageSearch(double lambda, const Options& options)
      : lambda_(lambda), options_(options) {}

  /// Searches from *leverage (rounded to {0, 1}) with the kernel of *likelihood, which is restored
  /// at the end (the continuation changes only its noise temporarily). Leaves the result in
  /// *leverage.
  ///
  /// Tied leverages: `groups` empty (the default) makes every sample its own flip unit; otherwise
  /// one id (>= 0, any values) per sample, and the samples sharing an id share one binary leverage
  /// (demonstrations that are good or bad as a whole). A group starts at the rounded mean of its
  /// members' rounded leverages and is flipped as a whole; the penalty stays lambda per flagged
  /// sample. Group gains are exact on both paths; a round costs one dense K^-1 (dense path) or 2
  /// solves per sample (sparse path), against diag(K^-1) plus a few solves for single samples.
  void Search(MarginalLikelihood* likelihood, Eigen::VectorXd* leverage, Summary* summary,
              const std::vector<int>& groups = {},
              const FlipContinuation& from = FlipContinuation()) const;

  /// Exact change of F for flipping each sample of `candidates` at binary `leverage`, given that
  /// *likelihood was just evaluated there. Public for tests (checked against direct evaluation).
  /// On the sparse path the other block's predictive variance conditions on the sample's neighbours
  /// in that block only (an upper bound of the exact variance); the search verifies every batch on
  /// the exact objective, so this affects the choice of flips, never the objective.
  static Eigen::VectorXd FlipGains(const MarginalLikelihood& likelihood,
                                   const Eigen::VectorXd& leverage, double lambda,
                                   const std::vector<int>& candidates);

  /// Exact change of F for inverting the labels of every member of each set (g_i -> 1 - g_i; the
  /// members may lie in either block), given that *likelihood was just evaluated at binary
  /// `leverage`. Exact on both paths (dense: from one K^-1; sparse: 2 |set| solves per set).
  static Eigen::VectorXd SetFlipGains(const MarginalLikelihood& likelihood,
                                      const Eigen::VectorXd& leverage, double lambda,
                                      const std::vector<std::vector<int>>& sets);

 private:
  double lambda_;
  Options options_;
};

}  // namespace levgp

#endif  // LEVGP_OPTIM_BINARY_LEVERAGE_SEARCH_H_
