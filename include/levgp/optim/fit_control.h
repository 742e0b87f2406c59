// What every stage of one fit shares, set once and passed down: the seed, the cancellation and the
// one callback through which a fit reports its progress and the states a resume continues from.
#ifndef LEVGP_OPTIM_FIT_CONTROL_H_
#define LEVGP_OPTIM_FIT_CONTROL_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <limits>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"

namespace levgp {

/// One report of a running fit (FitCallback::OnProgress).
struct LEVGP_EXPORT FitProgress {
  enum class Stage {
    kRobustStart,  ///< A concentration step of the robust start (or of the nearest-neighbour fit).
    kFlipSearch,   ///< A round of the binary flip search.
    kProximal,     ///< An iteration of PLM.
  };
  Stage stage = Stage::kRobustStart;
  /// The robust start's step, the flip search's round or PLM's iteration.
  int step = 0;
  /// The flip search's noise stage (-1 in the other stages).
  int noise_stage = -1;
  /// Samples the robust start's step leaves out of its fit, or the flip search has flagged.
  int samples_out = 0;
  /// F = -L + lambda R, L and the share of leverages below 1 (NaN where the stage has none).
  double objective = std::numeric_limits<double>::quiet_NaN();
  double log_marginal_likelihood = std::numeric_limits<double>::quiet_NaN();
  double sparsity = std::numeric_limits<double>::quiet_NaN();
  /// Seconds since the stage began.
  double seconds = 0.0;
};

/// The one interface a fit reports through. Both calls come from the fitting thread and must not
/// throw; the defaults do nothing, so a display overrides OnProgress alone and a checkpoint
/// writer OnCheckpoint alone.
class LEVGP_EXPORT FitCallback {
 public:
  virtual ~FitCallback() = default;
  /// After every robust start step, flip round and PLM iteration.
  virtual void OnProgress(const FitProgress& progress);
  /// After every accepted leverage iteration (PLM iteration or flip round) and every
  /// hyperparameter refit: the per-sample leverages, the current kernel (the fit's hyperparameters,
  /// not a noise stage's) and the flip search's noise stage (-1 outside it), the state a resume
  /// (StartRule::kGiven, ResumeOptions) continues from. The CLI's --checkpoint writes it.
  virtual void OnCheckpoint(const Eigen::VectorXd& leverage, const Kernel& kernel,
                            int search_stage);
};

/// What every stage of one fit shares (LeveragedGP fills it from FitOptions' seed, should_stop and
/// callback).
struct LEVGP_EXPORT FitControl {
  /// Seeds the start's jitter, the subsamples and the robust start.
  std::uint64_t seed = 1;
  /// Cancellation: polled by every optimiser at every iteration (PLM, flip search, LBFGS); when it
  /// returns true the fit stops, returns false and sets its Summary's cancelled. Must be cheap,
  /// thread-safe to call from the fitting thread (e.g. read a std::atomic<bool> set by a signal
  /// handler) and must not throw. May be empty.
  std::function<bool()> should_stop;
  /// Not owned; must outlive the fit. May be null.
  FitCallback* callback = nullptr;
};

}  // namespace levgp

#endif  // LEVGP_OPTIM_FIT_CONTROL_H_
