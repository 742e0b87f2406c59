// The options of one leveraged GP fit (LeveragedGP::Options), composed the way Ceres composes
// Solver::Options: what every stage shares (seed, cancellation, the callback) once at the top, then
// one group per concern. The groups are the strategy's (RobustFit::Options) plus the model's and
// the likelihood's; LeveragedGP passes each down once. docs/options.md lists every setting with
// its CLI flag and Python property (ctest option_lists checks the three against each other).
#ifndef LEVGP_MODEL_FIT_OPTIONS_H_
#define LEVGP_MODEL_FIT_OPTIONS_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/likelihood_options.h"
#include "levgp/optim/fit_control.h"
#include "levgp/optim/robust_fit.h"

namespace levgp {

/// The GP's prior mean (ModelOptions::mean).
enum class MeanFunction {
  kConstant,  ///< Each output's median (with centre_outputs; else 0).
  kLinear,    ///< A plane in the inputs per output, a + b^T x (universal kriging's linear trend).
};
LEVGP_EXPORT const char* ToString(MeanFunction mean);
/// Accepts "constant" and "linear".
LEVGP_EXPORT bool FromString(const std::string& text, MeanFunction* mean);

/// How several outputs share the kernel (ModelOptions::output_scale). One kernel, one
/// factorisation and one leverage per sample serve all outputs; what differs is each output's
/// scale. The kernel's signal and noise variances are in the first output's units, and output j's
/// are those times s_j^2, s_j its scale over the first output's (s_1 = 1: one output is never
/// rescaled).
enum class OutputScale {
  /// s_j from the robust standard deviations (1.4826 MAD) of the centred outputs: gross errors
  /// do not set it. The default.
  kRobust,
  /// s_j from the standard deviations, and each output centred on its mean instead of its median:
  /// scikit-learn's GaussianProcessRegressor(normalize_y=True), for comparisons with it.
  kStandard,
  /// No s_j: every output in its own units under one signal and noise variance (the model before
  /// per-output scales), where the output of the largest spread sets the kernel.
  kShared,
};
LEVGP_EXPORT const char* ToString(OutputScale scale);
/// Accepts "robust", "standard" and "shared".
LEVGP_EXPORT bool FromString(const std::string& text, OutputScale* scale);

/// The model the data are fitted to: how leverages modulate the kernel, and the prior mean and
/// scales of the outputs. Saved with the model (io/model_io.h): prediction needs them.
struct LEVGP_EXPORT ModelOptions {
  Modulation modulation = Modulation::kSmooth;
  /// Subtract each output's median before fitting and add it back in Predict: the GP prior has
  /// zero mean, and the median is not moved by outliers. Off gives the plain zero-mean model.
  bool centre_outputs = true;
  /// kLinear: the prior mean is a plane in the inputs, fitted to each output by least absolute
  /// deviations before the GP (robust to the gross errors the fit is for), and the GP models what
  /// the plane leaves; predictions add it back, so that far from the data they follow the plane
  /// rather than the median. For fields with a trend across the domain. Estimated once, robustly,
  /// not by generalised least squares under the GP. Not on the MPI ranks' samples.
  MeanFunction mean = MeanFunction::kConstant;
  /// With several outputs, each its own scale (OutputScale): two outputs of standard deviations
  /// 6.9 and 30.5 otherwise share one signal and noise variance, set by the larger. On the samples
  /// of the MPI ranks the outputs share one scale (kShared).
  OutputScale output_scale = OutputScale::kRobust;
};

/// Everything a LeveragedGP fit is told. The data's own structure (the groups of tied samples,
/// starting leverages) is an argument of LeveragedGP::Fit, not an option.
struct LEVGP_EXPORT FitOptions {
  // What every stage shares, once.
  /// Seeds the start's jitter, the subsamples and the robust start (the likelihood's probes and
  /// the full-scale model's inducing points keep their own seeds in `likelihood`).
  std::uint64_t seed = 1;
  /// Cancellation: polled by every optimiser at every iteration (PLM, flip search, LBFGS) and by
  /// every likelihood evaluation (unless likelihood.should_stop is set); when it returns true the
  /// fit stops, Fit returns false and Summary::cancelled is set. Must be cheap, thread-safe to call
  /// from the fitting thread (e.g. read a std::atomic<bool> set by a signal handler) and must not
  /// throw. May be empty.
  std::function<bool()> should_stop;
  /// The one interface the fit reports through: the progress of every stage, and the states a
  /// resume continues from (optim/fit_control.h). Not owned; must outlive Fit. May be null.
  FitCallback* callback = nullptr;

  // One group per concern.
  ModelOptions model;
  /// The solver (dense, CHOLMOD, full-scale, MUMPS, nearest-neighbour), gradients, memory limit.
  LikelihoodOptions likelihood;
  /// Which leverage search, its penalty (one lambda for every method) and its start.
  SearchOptions search;
  /// The robust start's trims, flags and refits.
  RobustStart::Options robust_start;
  /// Whether, from where and on how many samples the kernel's hyperparameters are fitted.
  HyperparameterOptions hyperparameters;
  /// Where a fit resumed from a checkpoint continues.
  ResumeOptions resume;

  bool IsValid(std::string* error) const;
  /// The strategy's groups (search, robust start, hyperparameters, resume), for RobustFit.
  RobustFit::Options StrategyOptions() const;
  /// The shared settings as RobustFit takes them.
  FitControl Control() const;
};

}  // namespace levgp

#endif  // LEVGP_MODEL_FIT_OPTIONS_H_
