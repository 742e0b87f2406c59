#include "levgp/optim/fit_control.h"

#include "optim/progress_hooks.h"

namespace levgp {

void FitCallback::OnProgress(const FitProgress&) {}

void FitCallback::OnCheckpoint(const Eigen::VectorXd&, const Kernel&, int) {}

namespace internal {

std::function<void(int, int, double)> StepProgress(FitCallback* callback) {
  if (callback == nullptr) return nullptr;
  return [callback](int step, int trimmed, double seconds) {
    FitProgress progress;
    progress.stage = FitProgress::Stage::kRobustStart;
    progress.step = step;
    progress.samples_out = trimmed;
    progress.seconds = seconds;
    callback->OnProgress(progress);
  };
}

std::function<void(int, int, double, int, double)> RoundProgress(FitCallback* callback, int n) {
  if (callback == nullptr) return nullptr;
  return [callback, n](int stage, int round, double objective, int flagged, double seconds) {
    FitProgress progress;
    progress.stage = FitProgress::Stage::kFlipSearch;
    progress.step = round;
    progress.noise_stage = stage;
    progress.samples_out = flagged;
    progress.objective = objective;
    progress.sparsity = n > 0 ? static_cast<double>(flagged) / n : 0.0;
    progress.seconds = seconds;
    callback->OnProgress(progress);
  };
}

std::function<void(int, double, double, double, double)> IterationProgress(FitCallback* callback) {
  if (callback == nullptr) return nullptr;
  return [callback](int iteration, double objective, double log_marginal_likelihood,
                    double sparsity, double seconds) {
    FitProgress progress;
    progress.stage = FitProgress::Stage::kProximal;
    progress.step = iteration;
    progress.objective = objective;
    progress.log_marginal_likelihood = log_marginal_likelihood;
    progress.sparsity = sparsity;
    progress.seconds = seconds;
    callback->OnProgress(progress);
  };
}

}  // namespace internal
}  // namespace levgp
