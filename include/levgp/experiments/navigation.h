// The planar-navigation experiment of the paper (Fig. 6, Fig. 7): learn a unicycle's policy from
// demonstrations of which a share were made for other reward maps.
//
// Set-up (our choices where the paper is silent; docs/experiments.md gives the reasons):
// - Reward map: a GP sample on [0, 1]^2 (RandomField, SE kernel, length scale 0.15), tabulated on a
//   regular grid and read by bilinear interpolation, so that planning costs no Fourier sums.
// - Unicycle: state (x, y, heading); control (v, w) from a discrete set, default v in {0.02, 0.05,
//   0.08}, w in {-pi/4, -pi/8, 0, pi/8, pi/4}; one step turns by w dt and then moves v dt along the
//   new heading; the position is clamped to the unit square (walls stop the agent).
// - Expert: receding-horizon exhaustive search over all control sequences of depth `lookahead` (3:
//   15^3 = 3375 sequences per step) maximising the discounted reward of the states reached.
// - Demonstrations: 50 trajectories of 5 state-action pairs from random starts; outlier
// trajectories
//   are the expert's trajectories for other, independent reward maps (one per outlier trajectory,
//   from a pool of five).
// - Policy: inputs (x, y, cos heading, sin heading), outputs (v, w) standardised per column, one
// shared
//   leverage per sample, groups = trajectory id; actions are clipped to the control ranges.
// - Expected reward: mean discounted return of the learned policy from 100 random starts over 10
// steps.
#ifndef LEVGP_EXPERIMENTS_NAVIGATION_H_
#define LEVGP_EXPERIMENTS_NAVIGATION_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/experiments/field_experiment.h"
#include "levgp/export.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

struct LEVGP_EXPORT UnicycleState {
  double x = 0.0;
  double y = 0.0;
  double heading = 0.0;
};

struct LEVGP_EXPORT UnicycleOptions {
  std::vector<double> linear_velocities = {0.02, 0.05, 0.08};
  std::vector<double> angular_velocities = {-0.7853981633974483, -0.39269908169872414, 0.0,
                                            0.39269908169872414, 0.7853981633974483};
  double dt = 1.0;
  double discount = 0.9;
  /// Depth of the exhaustive search (sequences: (|v| |w|)^lookahead).
  int lookahead = 3;
};

/// One step of the unicycle: turn by w dt, then move v dt along the new heading, clamped to [0,
/// 1]^2.
LEVGP_EXPORT UnicycleState StepUnicycle(const UnicycleState& state, double v, double w, double dt);

/// A reward on [0, 1]^2 tabulated at resolution x resolution nodes (node (a, b) at (a, b) /
/// (resolution - 1)), read by bilinear interpolation (points outside are clamped to the square).
class LEVGP_EXPORT RewardMap {
 public:
  /// Tabulates a field.
  RewardMap(const RandomField& field, int resolution);
  /// From node values: values(a, b) is the reward at x = a / (rows - 1), y = b / (cols - 1).
  explicit RewardMap(const Eigen::MatrixXd& values);
  double operator()(double x, double y) const;
  const Eigen::MatrixXd& values() const { return values_; }

 private:
  Eigen::MatrixXd values_;
};

/// sum_t discount^t rewards[t] (rewards[0] is the reward of the first state reached).
LEVGP_EXPORT double DiscountedReturn(const std::vector<double>& rewards, double discount);

struct LEVGP_EXPORT PlannedAction {
  double v = 0.0;
  double w = 0.0;
  double value = 0.0;  ///< Discounted reward of the best sequence.
};

/// The first action of the best control sequence of depth options.lookahead from `state`:
/// exhaustive search, value sum_k discount^k reward(s_{k+1}). Ties go to the first sequence in (v,
/// w) order.
LEVGP_EXPORT PlannedAction PlanExhaustive(const RewardMap& reward, const UnicycleState& state,
                                          const UnicycleOptions& options);

/// A policy: states (rows of x, y, heading) to actions (rows of v, w).
using Policy = std::function<bool(const Eigen::MatrixXd& states, Eigen::MatrixXd* actions,
                                  std::string* error)>;

/// Runs `policy` from each start for `horizon` steps (actions clipped to the control ranges) and
/// returns the mean discounted return; `paths` (optional) gets the horizon + 1 states of each
/// start.
LEVGP_EXPORT bool Rollout(const RewardMap& reward, const Policy& policy,
                          const Eigen::MatrixXd& starts, int horizon,
                          const UnicycleOptions& options, double* mean_return,
                          std::vector<std::vector<UnicycleState>>* paths, std::string* error);

/// The expert as a Policy (one exhaustive search per state).
LEVGP_EXPORT Policy ExpertPolicy(const RewardMap& reward, const UnicycleOptions& options);

/// What makes a bad demonstration (issue 12): optimal for another reward map (the paper's); a
/// novice (the planner with a one-step look-ahead on the right map, its turn rate perturbed by
/// Gaussian noise of sd pi/4 and clipped to the control range); an adversary (the planner
/// minimising the reward: it plans on the negated map).
enum class DemonstrationFault { kOtherMap, kNovice, kAdversary };

/// "other-map", "novice", "adversary".
LEVGP_EXPORT const char* ToString(DemonstrationFault fault);
/// Parses ToString's spellings; false for anything else.
LEVGP_EXPORT bool DemonstrationFaultFromString(const std::string& text, DemonstrationFault* fault);

struct LEVGP_EXPORT NavigationOptions {
  UnicycleOptions unicycle;
  int trajectories = 50;
  int steps = 5;              ///< State-action pairs per trajectory.
  double outlier_rate = 0.2;  ///< Share of trajectories made for other maps.
  int other_maps = 5;
  /// Kinds of the outlier trajectories, assigned in turn (outlier k gets kinds[k % size]).
  std::vector<DemonstrationFault> outlier_kinds = {DemonstrationFault::kOtherMap};
  double length_scale = 0.15;
  int features = 300;
  int map_resolution = 101;
  int evaluation_starts = 100;
  int horizon = 10;
  std::uint64_t seed = 1;
};

struct LEVGP_EXPORT NavigationProblem {
  RewardMap reward{Eigen::MatrixXd::Zero(2, 2)};
  Eigen::MatrixXd states;       ///< Demonstrated states (x, y, heading), trajectories x steps rows.
  Eigen::MatrixXd actions;      ///< Demonstrated actions (v, w).
  std::vector<int> trajectory;  ///< Trajectory id per sample.
  std::vector<bool> is_outlier;  ///< Per sample (whole trajectories).
  Eigen::MatrixXd starts;        ///< Evaluation starts (x, y, heading).
};

/// Deterministic in options (seed included).
LEVGP_EXPORT NavigationProblem MakeNavigationProblem(const NavigationOptions& options);

/// Policy inputs from states: (x, y, cos heading, sin heading).
LEVGP_EXPORT Eigen::MatrixXd PolicyFeatures(const Eigen::MatrixXd& states);

/// The navigation experiment's full-scale model: the library's, with a taper of 400 neighbours.
inline FullScaleOptions NavigationFullScale() {
  FullScaleOptions options;
  options.taper_neighbours = 400.0;
  return options;
}

struct LEVGP_EXPORT NavigationExperimentOptions {
  int runs = 30;
  std::vector<double> outlier_rates = {0.0, 0.05, 0.10, 0.20, 0.30, 0.40};
  std::vector<std::string> methods;  ///< Empty: LearnerNames().
  int threads = 0;
  std::uint64_t seed = 1;
  std::string out_dir;
  /// navigation_map.csv / navigation_trajectories.csv come from run 0 of the rate nearest this.
  double display_rate = 0.2;
  /// Rollouts per method written to navigation_trajectories.csv.
  int display_rollouts = 10;
  NavigationOptions problem;  ///< outlier_rate and seed are set per run.
  /// ARD length scales over the policy features (LearnerOptions::ard) for every GP method. At 50
  /// trajectories and 0 % outliers the oracle's return rose from 43 % to 64 % of the expert's
  /// (20 runs, docs/experiments.md); false gives the isotropic set-up of the first tables.
  bool ard = true;
  /// The full-scale model of every GP method above 5,000 samples (LearnerOptions::full_scale).
  /// Its taper holds 400 neighbours, not the library's 50 (chosen on 2-D fields): in the 4-D
  /// policy features 50 neighbours cover less than one length scale, and the oracle at 2,000
  /// trajectories rose from 76 % to 88 % of the expert's return (4 runs, paired +0.69 +- 0.09;
  /// docs/experiments.md). `levgp experiment --taper-neighbours` changes it.
  FullScaleOptions full_scale = NavigationFullScale();
  /// The leverage methods' solver (LearnerOptions::solver).
  SolverType solver = SolverType::kAuto;
  bool progress = true;
  /// Cancellation, polled by every run's fits and between runs; once it returns true the
  /// experiment fails with "cancelled (should_stop)" and writes nothing. Called from the worker
  /// threads: must be thread-safe (a std::atomic<bool> read). Empty: never stops.
  std::function<bool()> should_stop;

  bool IsValid(std::string* error) const;
};

struct LEVGP_EXPORT NavigationRunRecord {
  int rate_index = 0;
  double outlier_rate = 0.0;
  int run = 0;
  std::string method;
  bool success = false;
  std::string error;
  double expected_reward = 0.0;
  double expert_reward = 0.0;  ///< The expert's return from the same starts.
  double sparsity = 0.0;
  double recall = 0.0;
  double precision = 0.0;
  /// Detection per demonstration: a trajectory counts as flagged when the mean leverage of its
  /// samples is below 0.5 (a user drops or keeps whole demonstrations).
  double trajectory_recall = 0.0;
  double trajectory_precision = 0.0;
  double seconds = 0.0;
};

struct LEVGP_EXPORT NavigationExperimentResult {
  std::vector<std::string> methods;
  std::vector<std::string> notes;
  std::vector<NavigationRunRecord> records;
  /// Metrics expected_reward, sparsity, recall, precision, seconds, trajectory_recall,
  /// trajectory_precision; plus a row "Expert" per rate (expected_reward only, the rest NaN).
  std::vector<SummaryRow> summary;
  double seconds = 0.0;
};

LEVGP_EXPORT bool RunNavigationExperiment(const NavigationExperimentOptions& options,
                                          NavigationExperimentResult* result, std::string* error);

}  // namespace levgp

#endif  // LEVGP_EXPERIMENTS_NAVIGATION_H_
