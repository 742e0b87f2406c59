// Proximal linearized minimisation (PLM) of the leverages, Eqs. (9)-(11) of the paper:
//   minimise F(g) = f(g) + R(g) over the box [0, 1]^n,  f = -L (the negative log marginal
//   likelihood), R = lambda ||g - 1||_1 (l1), lambda/2 ||g - 1||^2 (l2) or 0 (none).
// Each step: gradient step on f, proximal map of R, clip to the box; the step size comes from
// backtracking on the sufficient-decrease condition of proximal gradient methods, so there is no
// hand-tuned step constant. Momentum (iPiano's inertial term by default, or FISTA) is restarted
// whenever the objective would increase.
#ifndef LEVGP_OPTIM_LEVERAGE_OPTIMIZER_H_
#define LEVGP_OPTIM_LEVERAGE_OPTIMIZER_H_

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/penalty.h"

namespace levgp {

/// The smooth part f of the objective, in the leverages (possibly tied, see LikelihoodObjective).
class LEVGP_EXPORT LeverageObjective {
 public:
  virtual ~LeverageObjective() = default;
  virtual int NumParameters() const = 0;
  /// f at `parameters`; the gradient too when `gradient` is not null. *log_marginal_likelihood gets
  /// L.
  virtual bool Evaluate(const Eigen::VectorXd& parameters, double* value, Eigen::VectorXd* gradient,
                        double* log_marginal_likelihood, std::string* error) = 0;
};

/// f = -L of a Likelihood (MarginalLikelihood or VecchiaLikelihood). With groups (one id in 0..G-1
/// per sample) the parameters are one leverage per group, shared by its samples (a whole
/// demonstration), and the gradient is summed.
class LEVGP_EXPORT LikelihoodObjective : public LeverageObjective {
 public:
  explicit LikelihoodObjective(Likelihood* likelihood, std::vector<int> groups = {});
  int NumParameters() const override;
  bool Evaluate(const Eigen::VectorXd& parameters, double* value, Eigen::VectorXd* gradient,
                double* log_marginal_likelihood, std::string* error) override;
  /// Per-sample leverages of per-group parameters (identity without groups).
  Eigen::VectorXd Expand(const Eigen::VectorXd& parameters) const;
  /// Per-group parameters of per-sample leverages: each group's mean (identity without groups;
  /// 0 for an id no sample has). A start for the tied parameters.
  Eigen::VectorXd GroupMeans(const Eigen::VectorXd& leverage) const;

 private:
  Likelihood* likelihood_;
  std::vector<int> groups_;
  int num_groups_ = 0;
};

/// The proximal map of t R followed by the clip to [0, 1] (Eq. 11), applied in place.
/// l1: soft-threshold of g - 1 by t lambda, then clip; l2: (u + t lambda) / (1 + t lambda), then
/// clip.
LEVGP_EXPORT void ProximalStep(Regularizer regularizer, double lambda, double step,
                               Eigen::VectorXd* u);
/// R(g).
LEVGP_EXPORT double RegularizerValue(Regularizer regularizer, double lambda,
                                     const Eigen::VectorXd& g);

/// Momentum of the proximal gradient iteration.
enum class Acceleration {
  kNone,      ///< Plain PLM: gradient at the iterate, one factorisation per accepted step.
  kFista,     ///< Beck & Teboulle's extrapolation: gradient at an extrapolated point (one more
              ///< factorisation per iteration), restarted when F increases.
  kInertial,  ///< iPiano (Ochs et al. 2014): heavy-ball term, gradient at the iterate.
};

/// Proximal linearized minimisation of F = f + R over [0, 1]^n (Eq. 11), with backtracking.
class LEVGP_EXPORT LeverageOptimizer {
 public:
  /// How PLM iterates; what it minimises (R and lambda) is the Penalty given with them.
  struct LEVGP_EXPORT Options {
    /// Stop when |F_{k-w} - F_k| <= w function_tolerance (1 + |F_k|), w = stall_window: the mean
    /// gain per iteration over the last w iterations is below 1e-5 of the objective. F grows with
    /// n, so at n = 5,000 that is about 0.03 nats per iteration, far below the lambda a single
    /// sample must pay to move. Lower it for a tighter optimum at more iterations.
    double function_tolerance = 1e-5;
    /// Iterations the function tolerance averages over: with momentum one iteration can gain
    /// almost nothing in the middle of a descent (at n = 20,000 a one-iteration test stopped
    /// 0.6% above the objective reached later).
    int stall_window = 3;
    /// Stop when the projected-gradient (gradient mapping) infinity norm falls below this.
    double gradient_tolerance = 1e-6;
    int max_iterations = 500;
    /// Momentum, restarted whenever F increases; either kind reaches a given objective in about
    /// half the iterations of plain PLM or less. kInertial by default: on the field benchmark
    /// (bench/README.md) it needs about half the factorisations of FISTA per iteration, and, the
    /// objective being non-convex, FISTA's extrapolation settled in a worse point (n = 20,000:
    /// 13557 against 13514 after 150 iterations).
    Acceleration acceleration = Acceleration::kInertial;
    /// Weight of the previous move in kInertial (iPiano's beta). iPiano's convergence proof asks
    /// beta < 1/2 with our backtracked step; 0.8 was faster in bench/ (0.4: 74 iterations at
    /// n = 10,000, 0.8: 44), and the restart on any increase of F keeps the iteration monotone.
    double inertia = 0.8;
    /// Backtracking: the trial step shrinks by this factor until sufficient decrease holds, and
    /// each iteration starts from the last accepted step times step_growth.
    double step_shrink = 0.5;
    double step_growth = 2.0;
    /// Cap the grown step by 1 / (the curvature of f measured along the last accepted move): a
    /// growth the last step already showed to be too large would only cost a rejected trial (one
    /// factorisation) before backtracking.
    bool curvature_step = true;
    int max_backtracks = 50;
    /// Called after every iteration (progress on stderr in the CLI). May be empty.
    std::function<void(int iteration, double objective, double log_marginal_likelihood,
                       double sparsity, double seconds)>
        progress;
    /// Polled before every iteration; returning true stops the run with Termination::kCancelled
    /// (the CLI sets it from SIGINT). Must be cheap and must not throw. May be empty.
    std::function<bool()> should_stop;
    /// Called after every accepted iteration with the current parameters (the CLI writes its
    /// --checkpoint from here, throttled). Must not throw. May be empty.
    std::function<void(const Eigen::VectorXd& parameters)> on_iterate;

    bool IsValid(std::string* error) const;
  };

  enum class Termination {
    kNotRun,
    kFunctionTolerance,
    kGradientTolerance,
    kMaxIterations,
    kNumericalFailure,
    kCancelled,  ///< Options::should_stop returned true; the parameters are the last iterate.
  };

  struct LEVGP_EXPORT IterationRecord {
    int iteration = 0;
    double objective = 0.0;
    double log_marginal_likelihood = 0.0;
    double step = 0.0;
    double projected_gradient_norm = 0.0;
    double sparsity = 0.0;
    double seconds = 0.0;
  };

  struct LEVGP_EXPORT Summary {
    Termination termination = Termination::kNotRun;
    std::string message = "Minimize was not called.";
    int iterations = 0;
    int evaluations = 0;  ///< Objective evaluations, backtracking included.
    /// Evaluations that also computed the gradient (each costs a selected inversion on the sparse
    /// path); the others only factorise.
    int gradient_evaluations = 0;
    int backtracks = 0;  ///< Rejected trial steps.
    double initial_objective = 0.0;
    double final_objective = 0.0;
    double final_log_marginal_likelihood = 0.0;
    /// Share of parameters below 1 - 1e-6 at the end.
    double sparsity = 0.0;
    double seconds = 0.0;
    std::vector<IterationRecord> trace;

    bool IsSolutionUsable() const;
    std::string BriefReport() const;
    std::string FullReport() const;
  };

  /// The default penalty (l1, kDefaultLambda) and options.
  LeverageOptimizer();
  explicit LeverageOptimizer(const Penalty& penalty);
  LeverageOptimizer(const Penalty& penalty, const Options& options)
      : penalty_(penalty), options_(options) {}

  /// Minimises from *parameters (the start, in [0, 1]) and leaves the result there.
  void Minimize(LeverageObjective* objective, Eigen::VectorXd* parameters, Summary* summary) const;

 private:
  Penalty penalty_;
  Options options_;
};

LEVGP_EXPORT const char* ToString(LeverageOptimizer::Termination termination);

/// Share of entries below 1 - threshold.
LEVGP_EXPORT double SparsityLevel(const Eigen::VectorXd& leverage, double threshold = 1e-6);

}  // namespace levgp

#endif  // LEVGP_OPTIM_LEVERAGE_OPTIMIZER_H_
