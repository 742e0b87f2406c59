// The sensory-field experiment of the paper (Fig. 4, Fig. 5), reproduced and extended: every method
// of LearnerNames() reconstructs a field from sensors of which a share read something else, for
// several outlier rates and many seeded runs, on synthetic GP fields (field.h) or on real measured
// fields.
//
// Metrics per method and run: RMSE of the predicted mean against the reference, sparsity (share of
// leverages below 1 - 1e-3), recall and precision of "leverage < 0.5" against the true outliers,
// and seconds of Fit + Predict. Runs are spread over threads; every number except the seconds is
// the same bit for bit whatever the thread count, because each run draws its seed from (seed, rate
// index, run) and each learner runs single-threaded.
#ifndef LEVGP_EXPERIMENTS_FIELD_EXPERIMENT_H_
#define LEVGP_EXPERIMENTS_FIELD_EXPERIMENT_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/export.h"

namespace levgp {

/// A reproducible 64-bit seed for one run, mixed (splitmix64) from the experiment seed and indices.
LEVGP_EXPORT std::uint64_t RunSeed(std::uint64_t seed, int rate_index, int run);

/// Methods whose fit scales past a few thousand samples with the Wendland kernel and CHOLMOD.
LEVGP_EXPORT std::vector<std::string> ScalableLearnerNames();

/// Real measured fields (../shared/datasets, copied into datasets/).
enum class RealField {
  kNone,    ///< Synthetic GP fields (field.h).
  kWalker,  ///< Walker Lake V on the full 260 x 300 grid; reference = the whole grid.
  kJura,    ///< Swiss Jura topsoil Co; sensors from the 259 prediction sites, reference = the 100
            ///< validation sites.
  kMeuse,   ///< Meuse log(zinc); sensors and reference = a seeded random split of the 155 sites.
};
LEVGP_EXPORT const char* ToString(RealField field);
/// Accepts "none", "walker", "jura", "meuse".
LEVGP_EXPORT bool FromString(const std::string& text, RealField* field);

/// A real field, standardised: coordinates scaled (one factor, aspect kept) into the unit square,
/// the variable to zero mean and unit variance over all its points.
struct LEVGP_EXPORT RealFieldData {
  RealField field = RealField::kNone;
  std::string variable;         ///< Name of the variable as reported ("V", "Co", "log(zinc)").
  Eigen::MatrixXd pool_inputs;  ///< Points sensors are drawn from (N x 2).
  Eigen::VectorXd pool_values;
  /// Fixed reference points (Walker: the grid, Jura: the validation set); empty for Meuse, whose
  /// reference is what a run does not draw as a sensor.
  Eigen::MatrixXd reference_inputs;
  Eigen::VectorXd reference_values;
};

/// Reads the copied CSV of `field` from datasets_dir (walker_exhaustive.csv, jura_prediction.csv +
/// jura_validation.csv, meuse_zinc.csv) and standardises it.
LEVGP_EXPORT bool LoadRealField(RealField field, const std::string& datasets_dir,
                                RealFieldData* data, std::string* error);

/// One run on a real field: n sensors at distinct random pool points; round(rate n) of them are
/// outliers that report the variable read at another random pool point (an independent location of
/// the same field, so the outlier values have the right marginal but the wrong place); sensor noise
/// is whatever the measurement had. Deterministic in (data, sensors, rate, seed). With Meuse the
/// reference is the pool points that are not sensors.
LEVGP_EXPORT FieldProblem MakeRealFieldProblem(const RealFieldData& data, int sensors,
                                               double outlier_rate, std::uint64_t seed);

struct LEVGP_EXPORT FieldExperimentOptions {
  /// Runs per outlier rate (the paper: 150).
  int runs = 150;
  std::vector<double> outlier_rates = {0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30};
  /// Sensors per run. Above kScalableSensors only ScalableLearnerNames() are run.
  int sensors = 200;
  /// Methods to run; empty means every name of LearnerNames().
  std::vector<std::string> methods;
  /// "auto" (se for sensors <= 2000, else wendland with CHOLMOD), "se" or "wendland".
  std::string kernel = "auto";
  /// Fit every method's kernel hyperparameters per run (true), or hold them at the data-driven
  /// start InitialKernel of the run's own data (false): for the scaled runs, where one fit per
  /// method and run costs minutes at n = 5,000 and far more at 50,000. The same untuned kernel for
  /// every method.
  bool fit_hyperparameters = true;
  /// Threads over runs (0: the machine's cores). Each learner runs single-threaded.
  int threads = 0;
  std::uint64_t seed = 1;
  /// Directory for runs.csv, summary.csv and the fields_rate<R>.csv / sensors_rate<R>.csv of run 0;
  /// empty writes nothing.
  std::string out_dir;
  /// Synthetic field settings; sensors, outlier_rate and seed are set per run.
  FieldOptions field;
  RealField real = RealField::kNone;
  /// Where the real data sets are (the project's datasets/).
  std::string datasets_dir = "datasets";
  /// Progress lines on stderr.
  bool progress = true;
  /// Cancellation, polled by every run's fits and between runs; once it returns true the
  /// experiment fails with "cancelled (should_stop)" and writes nothing. Called from the worker
  /// threads: must be thread-safe (a std::atomic<bool> read). Empty: never stops.
  std::function<bool()> should_stop;

  bool IsValid(std::string* error) const;
};

inline constexpr int kScalableSensors = 2000;

/// One method on one run.
struct LEVGP_EXPORT FieldRunRecord {
  int rate_index = 0;
  double outlier_rate = 0.0;
  int run = 0;
  std::string method;
  bool success = false;
  std::string error;
  double rmse = 0.0;
  double sparsity = 0.0;
  double recall = 0.0;
  double precision = 0.0;
  double seconds = 0.0;
};

/// Mean and standard error (sd / sqrt(runs)) of each metric over the successful runs.
struct LEVGP_EXPORT SummaryRow {
  std::string method;
  double outlier_rate = 0.0;
  int runs = 0;              ///< Successful runs.
  int failures = 0;          ///< Runs whose fit or prediction failed.
  std::vector<double> mean;  ///< One per metric, in the order of the metric names.
  std::vector<double> standard_error;
};

struct LEVGP_EXPORT FieldExperimentResult {
  std::vector<std::string> methods;     ///< Methods that were run.
  std::vector<std::string> notes;       ///< Skipped methods and why.
  std::vector<FieldRunRecord> records;  ///< Ordered by rate, run, method.
  std::vector<SummaryRow>
      summary;  ///< Ordered by rate, method; metrics rmse, sparsity, recall, precision, seconds.
  double seconds = 0.0;
};

/// Runs the experiment. Returns false on invalid options, unreadable real data, an unknown method
/// or an output that could not be written; failures of single fits are recorded, not fatal.
LEVGP_EXPORT bool RunFieldExperiment(const FieldExperimentOptions& options,
                                     FieldExperimentResult* result, std::string* error);

/// Mean and standard error of values (standard error 0 for fewer than two values).
LEVGP_EXPORT void MeanAndStandardError(const std::vector<double>& values, double* mean,
                                       double* standard_error);

/// Writes the example data set of the README: 200 sensors, 15% outliers, seed 2016, columns
/// x1,x2,y,is_outlier.
LEVGP_EXPORT bool WriteFieldExample(const std::string& path, std::string* error);

}  // namespace levgp

#endif  // LEVGP_EXPERIMENTS_FIELD_EXPERIMENT_H_
