// The components' own progress hooks (RobustStart, VecchiaFit, BinaryLeverageSearch,
// LeverageOptimizer: each its own signature) reporting through the fit's one FitCallback.
#ifndef LEVGP_SRC_OPTIM_PROGRESS_HOOKS_H_
#define LEVGP_SRC_OPTIM_PROGRESS_HOOKS_H_

#include <functional>

#include "levgp/optim/fit_control.h"

namespace levgp {
namespace internal {

/// A concentration step (RobustStart's steps, VecchiaFit::Options::progress); empty
/// for a null callback.
std::function<void(int step, int trimmed, double seconds)> StepProgress(FitCallback* callback);
/// A flip round (BinaryLeverageSearch::Options::progress) of a fit on n samples.
std::function<void(int stage, int round, double objective, int flagged, double seconds)>
RoundProgress(FitCallback* callback, int n);
/// A PLM iteration (LeverageOptimizer::Options::progress).
std::function<void(int iteration, double objective, double log_marginal_likelihood, double sparsity,
                   double seconds)>
IterationProgress(FitCallback* callback);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_OPTIM_PROGRESS_HOOKS_H_
