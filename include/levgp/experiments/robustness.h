// The contamination battery (`levgp experiment robustness`): methods of LearnerNames(), run
// through the Learner interface, reconstruct real and synthetic fields whose sensors are
// contaminated in five ways, at several rates, over seeded runs.
//
// Data sets: the synthetic GP field (field.h), Meuse log(zinc), Jura Co, Walker Lake V and German
// PM10 at the rural background stations of one day (datasets/pm10_2005-10-12.csv). Real
// coordinates are scaled into the unit square (aspect kept) and the variable standardised, as
// LoadRealField does.
//
// Contamination types (natural sd = population sd of the clean readings at the run's sensors;
// exactly round(rate n) sensors are contaminated):
//   none   nothing (the rate is ignored);
//   field  the sensor reads another location: the independent outlier field of the synthetic
//          set-up, or the variable at another random site of a real data set (as the field
//          experiment does);
//   spikes gross spikes: reading + s u sd, s = +-1 with equal odds, u ~ U[5, 50];
//   shift  a sensor that reads low: reading - u sd, u ~ U[3, 15];
//   blobs  clustered blobs: a random clean sensor and its nearest clean neighbours, 5-20 of them
//          (uniform), move together by one offset s u sd (u ~ U[3, 15], random sign per blob),
//          until the count is reached; the last blob takes what remains (it can be below 5).
//
// One run of a data set draws its sensors (and, for Meuse and PM10, its held-out reference) from
// RunSeed(seed, dataset id, run) whatever the contamination, so that every type and rate of a run
// contaminates the same clean problem: paired comparisons, and rate 0 of every type is the one
// clean cell "none" at rate 0, which the battery runs once.
#ifndef LEVGP_EXPERIMENTS_ROBUSTNESS_H_
#define LEVGP_EXPERIMENTS_ROBUSTNESS_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/experiments/field.h"
#include "levgp/experiments/field_experiment.h"
#include "levgp/export.h"

namespace levgp {

enum class Contamination { kNone, kField, kSpikes, kShift, kBlobs };
LEVGP_EXPORT const char* ToString(Contamination type);
/// Accepts "none", "field", "spikes", "shift", "blobs".
LEVGP_EXPORT bool FromString(const std::string& text, Contamination* type);
/// Every type, in the order the battery reports them.
LEVGP_EXPORT std::vector<Contamination> AllContaminations();

enum class BatteryDataset { kSynthetic, kMeuse, kJura, kWalker, kPm10 };
LEVGP_EXPORT const char* ToString(BatteryDataset dataset);
/// Accepts "synthetic", "meuse", "jura", "walker", "pm10".
LEVGP_EXPORT bool FromString(const std::string& text, BatteryDataset* dataset);
LEVGP_EXPORT std::vector<BatteryDataset> AllBatteryDatasets();

/// The file of the PM10 day under datasets/.
inline constexpr const char* kPm10File = "pm10_2005-10-12.csv";

/// A loaded data set of the battery. For kSynthetic only `field` (the generator's settings) is
/// used.
struct LEVGP_EXPORT BatteryData {
  BatteryDataset dataset = BatteryDataset::kSynthetic;
  FieldOptions field;
  /// Real data sets: standardised pool (and fixed reference for Walker and Jura; empty for Meuse
  /// and PM10, whose reference is a held-out third of the sites drawn per run).
  RealFieldData real;
};

/// Loads a data set from datasets_dir (the real ones through LoadRealField; PM10 from kPm10File,
/// the variable PM10 in ug/m3, standardised the same way). data->field (the synthetic generator's
/// settings) is kept as the caller set it.
LEVGP_EXPORT bool LoadBatteryData(BatteryDataset dataset, const std::string& datasets_dir,
                                  BatteryData* data, std::string* error);

/// One clean run: sensors, clean readings (is_outlier all false), reference, and what a `field`
/// contamination would read at each sensor.
struct LEVGP_EXPORT CleanProblem {
  FieldProblem problem;
  Eigen::VectorXd field_readings;
  /// Distinct sites among the sensors: n, unless the data set has fewer sites than n sensors, in
  /// which case every site is a sensor and the others are replicas of sites (cycled in a seeded
  /// order), moved by Gaussian jitter of sd kReplicaJitter x the median nearest-neighbour distance
  /// of the sites, with the site's reading.
  int distinct_sites = 0;
};
inline constexpr double kReplicaJitter = 0.1;

/// Deterministic in (data, sensors, seed). Meuse and PM10: round(N / 3) sites are held out as the
/// reference and sensors come from the other sites; Walker and Jura: the fixed reference;
/// synthetic: the 30 x 30 grid of MakeFieldProblem.
LEVGP_EXPORT CleanProblem MakeCleanProblem(const BatteryData& data, int sensors,
                                           std::uint64_t seed);

/// A contaminated run: problem.outputs are the contaminated readings, problem.is_outlier the
/// contaminated sensors.
struct LEVGP_EXPORT ContaminatedProblem {
  FieldProblem problem;
  Eigen::VectorXd offset;  ///< Contaminated minus clean reading, per sensor (0 on clean ones).
  std::vector<int> blob;   ///< kBlobs: blob id per sensor (-1 when clean); otherwise all -1.
  double natural_sd = 0.0;
  int contaminated = 0;
};

/// Contaminates round(rate n) sensors of `clean` (none for kNone), deterministically in the seed.
LEVGP_EXPORT ContaminatedProblem Contaminate(const CleanProblem& clean, Contamination type,
                                             double rate, std::uint64_t seed);

struct LEVGP_EXPORT RobustnessOptions {
  /// Seeded runs per cell (data set x type x rate).
  int runs = 20;
  std::vector<BatteryDataset> datasets = AllBatteryDatasets();
  std::vector<Contamination> types = AllContaminations();
  /// Rates in [0, 0.5). The clean cell (none, 0) runs when `none` is a type or 0 a rate; every
  /// other type runs at every positive rate.
  std::vector<double> rates = {0.0, 0.01, 0.05, 0.10, 0.20, 0.30};
  /// Sensors per run; above kScalableSensors only the scalable methods run (ScalableLearnerNames()
  /// and LfD-Ref, the plain GP on the clean samples).
  int sensors = 200;
  /// Methods; empty means DefaultRobustnessMethods().
  std::vector<std::string> methods;
  /// "auto" (se up to kScalableSensors sensors, else wendland with CHOLMOD), "se" or "wendland".
  std::string kernel = "auto";
  /// As FieldExperimentOptions::fit_hyperparameters.
  bool fit_hyperparameters = true;
  /// Threads over runs (0: the machine's cores); each learner runs single-threaded.
  int threads = 0;
  std::uint64_t seed = 1;
  /// Directory for runs.csv, summary.csv and notes.txt; empty writes nothing.
  std::string out_dir;
  std::string datasets_dir = "datasets";
  FieldOptions field;
  bool progress = true;
  /// Cancellation, polled by every run's fits and between runs; once it returns true the
  /// experiment fails with "cancelled (should_stop)" and writes nothing. Called from the worker
  /// threads: must be thread-safe (a std::atomic<bool> read). Empty: never stops.
  std::function<bool()> should_stop;

  bool IsValid(std::string* error) const;
};

/// RLfD-bin, LfD-GP, LfD-Ref, LfD-RGP, LfD-Trim, RRP.
LEVGP_EXPORT std::vector<std::string> DefaultRobustnessMethods();

/// Metrics of one method on one run, in the order of RobustnessMetricNames().
struct LEVGP_EXPORT RobustnessRecord {
  BatteryDataset dataset = BatteryDataset::kSynthetic;
  Contamination type = Contamination::kNone;
  double rate = 0.0;
  int run = 0;
  std::string method;
  int sensors = 0;
  int distinct_sites = 0;
  int contaminated = 0;
  double natural_sd = 0.0;
  bool success = false;
  std::string error;
  double rmse = 0.0;
  /// rmse / rmse of LfD-GP (of LfD-Ref) on the same run; NaN when that method is not run or failed.
  double ratio_plain = 0.0;
  double ratio_clean = 0.0;
  /// "leverage < 0.5" against the contaminated sensors (DetectionScores); LfD-Ref reports the
  /// oracle's flags.
  double recall = 0.0;
  double precision = 0.0;
  /// Flagged clean sensors / clean sensors.
  double false_alarm = 0.0;
  double seconds = 0.0;
};

/// rmse, ratio_plain, ratio_clean, recall, precision, false_alarm, seconds.
LEVGP_EXPORT std::vector<std::string> RobustnessMetricNames();

struct LEVGP_EXPORT RobustnessSummaryRow {
  BatteryDataset dataset = BatteryDataset::kSynthetic;
  Contamination type = Contamination::kNone;
  double rate = 0.0;
  std::string method;
  int runs = 0;      ///< Successful runs.
  int failures = 0;  ///< Failed fits or predictions.
  /// Per metric over the successful runs with a finite value (a ratio is NaN when its reference
  /// failed); mean NaN when there is none.
  std::vector<double> mean;
  std::vector<double> standard_error;
};

struct LEVGP_EXPORT RobustnessResult {
  std::vector<std::string> methods;
  std::vector<std::string> notes;
  std::vector<RobustnessRecord> records;      ///< Ordered by data set, cell, run, method.
  std::vector<RobustnessSummaryRow> summary;  ///< Ordered by data set, cell, method.
  double seconds = 0.0;
};

/// Runs the battery; false on invalid options, unreadable data, or outputs that cannot be written.
/// Failures of single fits are recorded, not fatal. Every number but the seconds is the same bit
/// for bit whatever the thread count.
LEVGP_EXPORT bool RunRobustnessExperiment(const RobustnessOptions& options,
                                          RobustnessResult* result, std::string* error);

}  // namespace levgp

#endif  // LEVGP_EXPERIMENTS_ROBUSTNESS_H_
