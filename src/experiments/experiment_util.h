// Private helpers shared by the two experiments: CSV text with a string column, progress lines, and
// the per-thread run loop with an exception firewall.
#ifndef LEVGP_SRC_EXPERIMENTS_EXPERIMENT_UTIL_H_
#define LEVGP_SRC_EXPERIMENTS_EXPERIMENT_UTIL_H_

#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/io/dataset_io.h"
#include "levgp/model/learner.h"

namespace levgp {
namespace internal {

/// One CSV line; numbers as FormatDouble (17 significant digits; "nan" for NaN).
class CsvLine {
 public:
  CsvLine& Add(const std::string& text) {
    Separate();
    text_ += text;
    return *this;
  }
  CsvLine& Add(double value) { return Add(FormatDouble(value)); }
  CsvLine& Add(int value) { return Add(std::to_string(value)); }
  std::string Text() const { return text_ + "\n"; }

 private:
  void Separate() {
    if (!first_) text_ += ",";
    first_ = false;
  }
  std::string text_;
  bool first_ = true;
};

/// Rate as an integer percentage for file names ("fields_rate20.csv").
inline int RatePercent(double rate) { return static_cast<int>(rate * 100.0 + 0.5); }

/// Throttled progress on stderr: "<label>: 12/300 runs, 4.1 s elapsed".
class Progress {
 public:
  Progress(std::string label, int total, bool enabled)
      : label_(std::move(label)),
        total_(total),
        enabled_(enabled),
        start_(std::chrono::steady_clock::now()) {}
  void Done() {
    const int done = ++done_;
    if (!enabled_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    const double elapsed = Elapsed();
    if (done == total_ || elapsed - last_ >= 2.0) {
      last_ = elapsed;
      std::fprintf(stderr, "%s: %d/%d runs done, %.1f s elapsed\n", label_.c_str(), done, total_,
                   elapsed);
    }
  }
  double Elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::string label_;
  int total_;
  bool enabled_;
  std::chrono::steady_clock::time_point start_;
  std::atomic<int> done_{0};
  std::mutex mutex_;
  double last_ = -1e300;
};

/// Calls task(i) for i in [0, count) on `threads` threads (0: the machine's cores), each task once;
/// exceptions are caught inside and returned as messages (first one wins). Once should_stop (called
/// from the worker threads) returns true the remaining tasks are skipped and ParallelFor fails
/// with "cancelled (should_stop)", whatever the tasks that were running reported.
bool ParallelFor(int count, int threads, const std::function<void(int)>& task, std::string* error,
                 const std::function<bool()>& should_stop = {});

/// The checks every experiment's options share: runs >= 1 and a non-empty list of outlier rates in
/// [0, 1). Names the bad field in *error.
bool CheckRunsAndRates(int runs, const std::vector<double>& outlier_rates, std::string* error);

/// Seconds since `start`.
inline double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

/// Fits `method` on a field problem and predicts its grid: the experiments' one way of running a
/// method. LfD-Ref fits the clean samples only and reports the oracle's leverages (1 on inliers,
/// 0 on outliers). *mean: the grid prediction of the first output; *leverage: n per-sample trusts.
/// False (with *error) when the fit or the prediction fails, is not finite, or the leverages have
/// the wrong size; *seconds is the time of Fit + Predict either way.
bool FitAndPredictField(const std::string& method, const FieldProblem& problem,
                        const LearnerOptions& options, Eigen::VectorXd* mean,
                        Eigen::VectorXd* leverage, double* seconds, std::string* error);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_EXPERIMENTS_EXPERIMENT_UTIL_H_
