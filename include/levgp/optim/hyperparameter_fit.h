// Kernel hyperparameters by maximum marginal likelihood at fixed leverages: Ceres' GradientProblem
// with LBFGS on the log hyperparameters (Ceres appears only in the implementation).
#ifndef LEVGP_OPTIM_HYPERPARAMETER_FIT_H_
#define LEVGP_OPTIM_HYPERPARAMETER_FIT_H_

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {

/// Above this many samples a fit's hyperparameter fits (the robust start's steps too) run on a
/// seeded subsample of this size (HyperparameterOptions::subsample, RobustStart): on all 5,000
/// samples of a field one RLfD-bin fit took 568 s, most of it in the alternating fits.
inline constexpr int kDefaultHyperparameterSubsample = 2000;

/// Maximum marginal likelihood (Eq. 4) in the log hyperparameters at fixed leverages (Ceres LBFGS).
class LEVGP_EXPORT HyperparameterFit {
 public:
  struct LEVGP_EXPORT Options {
    /// Short names (see Kernel::HyperparameterNames) held at their current value.
    std::vector<std::string> fixed;
    /// Box on each log hyperparameter, imposed by the smooth reparametrisation
    /// log theta = lo + (hi - lo) sigmoid(u) because GradientProblem takes no bounds. Empty means
    /// the data-driven defaults of DefaultLogBounds.
    Eigen::VectorXd lower_log_bounds;
    Eigen::VectorXd upper_log_bounds;
    int max_iterations = 100;
    /// On the sparse path (compact kernel, CHOLMOD), with the default bounds: the support radius
    /// may not grow past the radius whose ball holds this many samples on average
    /// (RadiusForNeighbours). Uncapped, the line search of a 5,000-sample field tried radii that
    /// made K dense (30-50 s per evaluation; the fit had not finished after 5 minutes). The
    /// likelihood may prefer wider supports: raise it (0: no cap) to trade time for that.
    double max_mean_neighbours = 150.0;
    /// When > 0 (and the bounds are the defaults): the support radius's upper bound, in place of
    /// the max_mean_neighbours cap of this likelihood's own inputs. LeveragedGP sets it from all of
    /// the data when it fits the hyperparameters on a subsample.
    double max_support_radius = 0.0;
    double function_tolerance = 1e-9;
    double gradient_tolerance = 1e-8;
    /// Polled after every LBFGS iteration; returning true stops the fit (Summary::cancelled; the
    /// best kernel so far is kept, never one worse than the start). Must not throw. May be empty.
    std::function<bool()> should_stop;

    bool IsValid(int num_hyperparameters, std::string* error) const;
  };

  struct LEVGP_EXPORT Summary {
    bool converged = false;
    std::string message = "Fit was not called.";
    int iterations = 0;
    int evaluations = 0;  ///< Likelihood evaluations of the line searches (each one factorisation).
    bool cancelled = false;  ///< Stopped by Options::should_stop.
    double initial_log_marginal_likelihood = 0.0;
    double final_log_marginal_likelihood = 0.0;
    double seconds = 0.0;
    std::string BriefReport() const;
  };

  HyperparameterFit();
  explicit HyperparameterFit(const Options& options) : options_(options) {}

  /// Maximises L over the free log hyperparameters of likelihood->kernel() at fixed leverage;
  /// leaves the best kernel in the likelihood and returns it in *kernel. Returns false on numerical
  /// failure, and for a full-scale likelihood (it has no hyperparameter gradient: RobustFit fits
  /// those hyperparameters by the exact GP on a subsample). Any Likelihood with hyperparameter
  /// gradients: MarginalLikelihood or VecchiaLikelihood.
  bool Fit(Likelihood* likelihood, const Eigen::VectorXd& leverage, Kernel* kernel,
           Summary* summary) const;

 private:
  Options options_;
};

/// Bounds that keep hyperparameters in a range the data can identify: signal variance within
/// [1e-4, 1e2] x var(y); length scale (or radius) within [1e-3, 10] x the diameter of the inputs;
/// noise within [1e-8, 10] x var(y); ARD scales within [1e-3, 1e3].
LEVGP_EXPORT void DefaultLogBounds(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                   const Kernel& kernel, Eigen::VectorXd* lower,
                                   Eigen::VectorXd* upper);

/// The support radius (in the kernel's ARD-scaled units) whose ball around a sample holds
/// `neighbours` other samples on average: a quantile of the distances of up to 200 x 200 sampled
/// pairs, so clustered inputs (trajectories) are measured as they are. When that is every sample,
/// the largest sampled distance.
LEVGP_EXPORT double RadiusForNeighbours(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                                        double neighbours);
/// The same for samples on the MPI ranks (rank 0): the sampled rows are gathered, the same radius.
LEVGP_EXPORT double RadiusForNeighbours(const RankSamples& samples, const Kernel& kernel,
                                        double neighbours);

/// A starting kernel for data nobody tuned: g2 = var(y), noise = var(y)/10, length scale a tenth of
/// the inputs' diameter (SE and Matern: l2 = that squared), Wendland radius with about 30
/// neighbours inside (RadiusForNeighbours). smoothness: Matern's nu - 1/2 (the others ignore it).
LEVGP_EXPORT Kernel InitialKernel(KernelType type, const Eigen::MatrixXd& inputs,
                                  const Eigen::MatrixXd& outputs, int smoothness = 1);
/// The same for samples on the MPI ranks (rank 0), from the variance and extent summed there and
/// the sampled rows gathered: equal to the one-process kernel up to the variance's rounding.
LEVGP_EXPORT Kernel InitialKernel(KernelType type, const RankSamples& samples, int smoothness = 1);

}  // namespace levgp

#endif  // LEVGP_OPTIM_HYPERPARAMETER_FIT_H_
