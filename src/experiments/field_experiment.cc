#include "levgp/experiments/field_experiment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <random>
#include <set>

#include "experiments/experiment_util.h"
#include "kernels/enum_names.h"
#include "levgp/io/dataset_io.h"
#include "levgp/model/learner.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {

namespace {

constexpr double kSparseBelow = 1.0 - 1e-3;  // Sparsity: share of leverages below this.
constexpr double kFlagBelow = 0.5;           // Detection: leverage below this flags an outlier.
const char* const kMetricNames[] = {"rmse", "sparsity", "recall", "precision", "seconds"};
constexpr int kMetrics = 5;

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

double Sparsity(const Eigen::VectorXd& leverage) {
  if (leverage.size() == 0) return 0.0;
  return static_cast<double>((leverage.array() < kSparseBelow).count()) / leverage.size();
}

// Column `name` of a table read from datasets_dir, or an error naming the file.
bool ReadColumns(const std::string& path, const std::vector<std::string>& names,
                 Eigen::MatrixXd* out, std::string* error) {
  Table table;
  if (!ReadCsv(path, &table, error)) return false;
  return SelectColumns(table, names, out, error);
}

// Unit square with aspect kept: one offset per axis, one common scale.
void StandardiseCoordinates(const Eigen::MatrixXd& all, Eigen::MatrixXd* points) {
  const Eigen::RowVectorXd lo = all.colwise().minCoeff();
  const double scale = (all.colwise().maxCoeff() - lo).maxCoeff();
  *points = ((points->rowwise() - lo) / scale).eval();
}

struct RunOutput {
  std::vector<FieldRunRecord> records;
  // Run 0 only: predictions on the reference points and leverages per method.
  FieldProblem problem;
  std::vector<Eigen::VectorXd> predictions;
  std::vector<Eigen::VectorXd> leverages;
};

}  // namespace

std::uint64_t RunSeed(std::uint64_t seed, int rate_index, int run) {
  return SplitMix64(SplitMix64(SplitMix64(seed) ^ static_cast<std::uint64_t>(rate_index)) ^
                    static_cast<std::uint64_t>(run));
}

std::vector<std::string> ScalableLearnerNames() {
  return {"RLfD-bin", "RLfD-l1", "LfD-GP", "LfD-kNN"};
}

namespace {
constexpr internal::EnumName<RealField> kRealFieldNames[] = {
    {RealField::kNone, "none"},
    {RealField::kWalker, "walker"},
    {RealField::kJura, "jura"},
    {RealField::kMeuse, "meuse"},
};
}  // namespace

const char* ToString(RealField field) { return internal::NameOf(kRealFieldNames, field); }

bool FromString(const std::string& text, RealField* field) {
  return internal::ValueOf(kRealFieldNames, text, field);
}

bool LoadRealField(RealField field, const std::string& datasets_dir, RealFieldData* data,
                   std::string* error) {
  *data = RealFieldData();
  data->field = field;
  Eigen::MatrixXd pool, reference;
  switch (field) {
    case RealField::kNone:
      *error = "no real field selected";
      return false;
    case RealField::kWalker:
      // V: the more skewed of the two Walker Lake variables, the one geostatistics texts map.
      data->variable = "V";
      if (!ReadColumns(datasets_dir + "/walker_exhaustive.csv", {"X", "Y", "V"}, &pool, error))
        return false;
      break;
    case RealField::kJura:
      // Co: the Jura metal with the clearest spatial structure at the sampling scale.
      data->variable = "Co";
      if (!ReadColumns(datasets_dir + "/jura_prediction.csv", {"Xloc", "Yloc", "Co"}, &pool,
                       error) ||
          !ReadColumns(datasets_dir + "/jura_validation.csv", {"Xloc", "Yloc", "Co"}, &reference,
                       error))
        return false;
      break;
    case RealField::kMeuse:
      // log(zinc), as the Meuse data are usually modelled (zinc is log-normal-like).
      data->variable = "log(zinc)";
      if (!ReadColumns(datasets_dir + "/meuse.csv", {"x", "y", "zinc"}, &pool, error)) return false;
      pool.col(2) = pool.col(2).array().log().matrix();
      break;
  }
  // Meuse has no fixed reference (an empty matrix, which a comma initializer refuses).
  Eigen::MatrixXd all(pool.rows() + reference.rows(), 3);
  all.topRows(pool.rows()) = pool;
  if (reference.rows() > 0) all.bottomRows(reference.rows()) = reference;
  const double mean = all.col(2).mean();
  const double sd = std::sqrt((all.col(2).array() - mean).square().mean());
  Eigen::MatrixXd pool_xy = pool.leftCols(2);
  StandardiseCoordinates(all.leftCols(2), &pool_xy);
  data->pool_inputs = pool_xy;
  data->pool_values = (pool.col(2).array() - mean) / sd;
  if (field == RealField::kWalker) {
    data->reference_inputs = data->pool_inputs;
    data->reference_values = data->pool_values;
  } else if (reference.rows() > 0) {
    Eigen::MatrixXd reference_xy = reference.leftCols(2);
    StandardiseCoordinates(all.leftCols(2), &reference_xy);
    data->reference_inputs = reference_xy;
    data->reference_values = (reference.col(2).array() - mean) / sd;
  }
  return true;
}

FieldProblem MakeRealFieldProblem(const RealFieldData& data, int sensors, double outlier_rate,
                                  std::uint64_t seed) {
  std::mt19937_64 seeds(seed);
  std::mt19937_64 locations(seeds()), choice(seeds()), readings(seeds());
  const int pool = static_cast<int>(data.pool_inputs.rows());
  const int n = std::min(sensors, pool);
  // Partial Fisher-Yates: the first n of `order` are the sensors, the rest are unused pool points.
  std::vector<int> order(pool);
  std::iota(order.begin(), order.end(), 0);
  for (int i = 0; i < n; ++i) {
    std::uniform_int_distribution<int> pick(i, pool - 1);
    std::swap(order[i], order[pick(locations)]);
  }
  FieldProblem p;
  p.inputs.resize(n, 2);
  p.outputs.resize(n, 1);
  p.is_outlier.assign(n, false);
  std::vector<int> sensor_order(n);
  std::iota(sensor_order.begin(), sensor_order.end(), 0);
  std::shuffle(sensor_order.begin(), sensor_order.end(), choice);
  const int outliers = static_cast<int>(std::lround(outlier_rate * n));
  for (int k = 0; k < outliers && k < n; ++k) p.is_outlier[sensor_order[k]] = true;
  std::uniform_int_distribution<int> any(0, pool - 1);
  for (int i = 0; i < n; ++i) {
    const int at = order[i];
    p.inputs.row(i) = data.pool_inputs.row(at);
    int read = at;
    if (p.is_outlier[i]) {
      while (read == at) read = any(readings);
    }
    p.outputs(i, 0) = data.pool_values[read];
  }
  if (data.reference_inputs.rows() > 0) {
    p.grid_inputs = data.reference_inputs;
    p.grid_truth = data.reference_values;
  } else {
    const int rest = pool - n;
    p.grid_inputs.resize(rest, 2);
    p.grid_truth.resize(rest);
    // The held-out points in pool order (sorted), so that the reference does not depend on the
    // order of the draw.
    std::vector<int> held(order.begin() + n, order.end());
    std::sort(held.begin(), held.end());
    for (int k = 0; k < rest; ++k) {
      p.grid_inputs.row(k) = data.pool_inputs.row(held[k]);
      p.grid_truth[k] = data.pool_values[held[k]];
    }
  }
  return p;
}

bool FieldExperimentOptions::IsValid(std::string* error) const {
  if (!internal::CheckRunsAndRates(runs, outlier_rates, error)) return false;
  if (sensors < 10) {
    *error = "sensors must be at least 10";
    return false;
  }
  if (kernel != "auto" && kernel != "se" && kernel != "wendland") {
    *error = "kernel must be auto, se or wendland, got '" + kernel + "'";
    return false;
  }
  if (threads < 0) {
    *error = "threads must be non-negative";
    return false;
  }
  const std::vector<std::string> known = LearnerNames();
  for (const std::string& method : methods) {
    if (std::find(known.begin(), known.end(), method) == known.end()) {
      std::string list;
      for (const std::string& name : known) list += (list.empty() ? "" : ", ") + name;
      *error = "unknown method '" + method + "' (known: " + list + ")";
      return false;
    }
  }
  return true;
}

void MeanAndStandardError(const std::vector<double>& values, double* mean, double* standard_error) {
  const int n = static_cast<int>(values.size());
  if (n == 0) {
    *mean = std::numeric_limits<double>::quiet_NaN();
    *standard_error = std::numeric_limits<double>::quiet_NaN();
    return;
  }
  double sum = 0.0;
  for (double v : values) sum += v;
  *mean = sum / n;
  if (n < 2) {
    *standard_error = 0.0;
    return;
  }
  double squares = 0.0;
  for (double v : values) squares += (v - *mean) * (v - *mean);
  *standard_error = std::sqrt(squares / (n - 1) / n);
}

namespace {

// Fits one method on one problem and fills the record; LfD-Ref fits the inliers only and reports
// the oracle's leverages (1 on inliers, 0 on outliers).
void FitOne(const std::string& method, const FieldProblem& problem, const LearnerOptions& options,
            FieldRunRecord* record, Eigen::VectorXd* prediction, Eigen::VectorXd* leverage) {
  std::string error;
  if (!internal::FitAndPredictField(method, problem, options, prediction, leverage,
                                    &record->seconds, &error)) {
    record->success = false;
    record->error = error;
    return;
  }
  record->success = true;
  record->rmse = Rmse(*prediction, problem.grid_truth);
  record->sparsity = Sparsity(*leverage);
  DetectionScores(*leverage, problem.is_outlier, kFlagBelow, &record->recall, &record->precision);
}

bool WriteRunOutputs(const FieldExperimentOptions& options, const FieldExperimentResult& result,
                     const std::vector<RunOutput>& outputs, std::string* error) {
  const std::string& dir = options.out_dir;
  std::string runs =
      "rate_index,outlier_rate,run,method,success,rmse,sparsity,recall,precision,seconds\n";
  for (const FieldRunRecord& r : result.records) {
    runs += internal::CsvLine()
                .Add(r.rate_index)
                .Add(r.outlier_rate)
                .Add(r.run)
                .Add(r.method)
                .Add(r.success ? 1 : 0)
                .Add(r.rmse)
                .Add(r.sparsity)
                .Add(r.recall)
                .Add(r.precision)
                .Add(r.seconds)
                .Text();
  }
  if (!WriteFileAtomically(dir + "/runs.csv", runs, error)) return false;
  std::string summary = "method,outlier_rate,runs,failures";
  for (const char* metric : kMetricNames)
    summary += std::string(",") + metric + "_mean," + metric + "_se";
  summary += "\n";
  for (const SummaryRow& row : result.summary) {
    internal::CsvLine line;
    line.Add(row.method).Add(row.outlier_rate).Add(row.runs).Add(row.failures);
    for (int m = 0; m < kMetrics; ++m) line.Add(row.mean[m]).Add(row.standard_error[m]);
    summary += line.Text();
  }
  if (!WriteFileAtomically(dir + "/summary.csv", summary, error)) return false;
  // Run 0 of every rate: the reconstruction on the reference points and the leverages.
  for (size_t r = 0; r < options.outlier_rates.size(); ++r) {
    const RunOutput& out = outputs[r * options.runs];
    const int percent = internal::RatePercent(options.outlier_rates[r]);
    std::string fields = "x1,x2,truth";
    for (const std::string& m : result.methods) fields += "," + m;
    fields += "\n";
    for (Eigen::Index i = 0; i < out.problem.grid_inputs.rows(); ++i) {
      internal::CsvLine line;
      line.Add(out.problem.grid_inputs(i, 0)).Add(out.problem.grid_inputs(i, 1));
      line.Add(out.problem.grid_truth[i]);
      for (const Eigen::VectorXd& p : out.predictions)
        line.Add(p.size() > i ? p[i] : std::numeric_limits<double>::quiet_NaN());
      fields += line.Text();
    }
    if (!WriteFileAtomically(dir + "/fields_rate" + std::to_string(percent) + ".csv", fields,
                             error))
      return false;
    std::string sensors = "x1,x2,y,is_outlier";
    for (const std::string& m : result.methods) sensors += ",leverage_" + m;
    sensors += "\n";
    for (Eigen::Index i = 0; i < out.problem.inputs.rows(); ++i) {
      internal::CsvLine line;
      line.Add(out.problem.inputs(i, 0))
          .Add(out.problem.inputs(i, 1))
          .Add(out.problem.outputs(i, 0));
      line.Add(out.problem.is_outlier[i] ? 1 : 0);
      for (const Eigen::VectorXd& g : out.leverages)
        line.Add(g.size() > i ? g[i] : std::numeric_limits<double>::quiet_NaN());
      sensors += line.Text();
    }
    if (!WriteFileAtomically(dir + "/sensors_rate" + std::to_string(percent) + ".csv", sensors,
                             error))
      return false;
  }
  std::string notes;
  for (const std::string& note : result.notes) notes += note + "\n";
  return WriteFileAtomically(dir + "/notes.txt", notes, error);
}

}  // namespace

bool RunFieldExperiment(const FieldExperimentOptions& options, FieldExperimentResult* result,
                        std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  *result = FieldExperimentResult();
  if (!options.IsValid(error)) return false;
  RealFieldData real;
  if (options.real != RealField::kNone &&
      !LoadRealField(options.real, options.datasets_dir, &real, error))
    return false;

  const std::vector<std::string> requested =
      options.methods.empty() ? LearnerNames() : options.methods;
  const bool large = options.sensors > kScalableSensors;
  const std::vector<std::string> scalable = ScalableLearnerNames();
  for (const std::string& m : requested) {
    if (large && std::find(scalable.begin(), scalable.end(), m) == scalable.end()) {
      result->notes.push_back(m + ": skipped, its fit does not scale to " +
                              std::to_string(options.sensors) + " sensors (dense O(n^3) or worse)");
      continue;
    }
    result->methods.push_back(m);
  }
  if (result->methods.empty()) {
    *error = "no method left to run";
    return false;
  }
  LearnerOptions learner_options;
  learner_options.threads = 1;
  learner_options.should_stop = options.should_stop;
  const std::string kernel =
      options.kernel == "auto" ? (large ? "wendland" : "se") : options.kernel;
  learner_options.kernel = kernel == "se" ? KernelType::kSquaredExponential : KernelType::kWendland;
  if (kernel == "wendland") learner_options.hyperparameters = Kernel::Wendland(1.0, 0.1, 0.01);

  const int rates = static_cast<int>(options.outlier_rates.size());
  const int tasks = rates * options.runs;
  const int methods = static_cast<int>(result->methods.size());
  std::vector<RunOutput> outputs(tasks);
  internal::Progress progress(
      std::string("field") + (options.real == RealField::kNone
                                  ? ""
                                  : std::string(" (") + ToString(options.real) + ")"),
      tasks, options.progress);
  const auto task = [&](int t) {
    const int rate_index = t / options.runs, run = t % options.runs;
    const double rate = options.outlier_rates[rate_index];
    const std::uint64_t seed = RunSeed(options.seed, rate_index, run);
    FieldProblem problem;
    if (options.real == RealField::kNone) {
      FieldOptions field = options.field;
      field.sensors = options.sensors;
      field.outlier_rate = rate;
      field.seed = seed;
      problem = MakeFieldProblem(field);
    } else {
      problem = MakeRealFieldProblem(real, options.sensors, rate, seed);
    }
    LearnerOptions run_options = learner_options;
    run_options.seed = seed;
    if (!options.fit_hyperparameters) {
      run_options.fit_hyperparameters = false;
      run_options.hyperparameters =
          InitialKernel(run_options.kernel, problem.inputs, problem.outputs);
    }
    RunOutput& out = outputs[t];
    out.records.resize(methods);
    out.predictions.resize(methods);
    out.leverages.resize(methods);
    for (int m = 0; m < methods; ++m) {
      FieldRunRecord& record = out.records[m];
      record.rate_index = rate_index;
      record.outlier_rate = rate;
      record.run = run;
      record.method = result->methods[m];
      try {
        FitOne(record.method, problem, run_options, &record, &out.predictions[m],
               &out.leverages[m]);
      } catch (const std::exception& e) {
        record.success = false;
        record.error = std::string("exception: ") + e.what();
      }
    }
    if (run == 0) {
      out.problem = std::move(problem);
    } else {
      out.predictions.clear();
      out.leverages.clear();
    }
    progress.Done();
  };
  if (!internal::ParallelFor(tasks, options.threads, task, error, options.should_stop))
    return false;

  for (const RunOutput& out : outputs)
    for (const FieldRunRecord& record : out.records) result->records.push_back(record);
  for (int r = 0; r < rates; ++r) {
    for (int m = 0; m < methods; ++m) {
      SummaryRow row;
      row.method = result->methods[m];
      row.outlier_rate = options.outlier_rates[r];
      std::vector<std::vector<double>> values(kMetrics);
      for (int run = 0; run < options.runs; ++run) {
        const FieldRunRecord& rec = outputs[r * options.runs + run].records[m];
        if (!rec.success) {
          ++row.failures;
          continue;
        }
        ++row.runs;
        const double metric[kMetrics] = {rec.rmse, rec.sparsity, rec.recall, rec.precision,
                                         rec.seconds};
        for (int k = 0; k < kMetrics; ++k) values[k].push_back(metric[k]);
      }
      row.mean.resize(kMetrics);
      row.standard_error.resize(kMetrics);
      for (int k = 0; k < kMetrics; ++k)
        MeanAndStandardError(values[k], &row.mean[k], &row.standard_error[k]);
      result->summary.push_back(row);
    }
  }
  // The first failure message of each method, so that a failing method says why.
  std::set<std::string> reported;
  for (const FieldRunRecord& record : result->records) {
    if (!record.success && reported.insert(record.method).second)
      result->notes.push_back(record.method + ": failed at rate " +
                              FormatDouble(record.outlier_rate) + " run " +
                              std::to_string(record.run) + ": " + record.error);
  }
  result->seconds = internal::SecondsSince(start);
  if (!options.out_dir.empty() && !WriteRunOutputs(options, *result, outputs, error)) return false;
  return true;
}

bool WriteFieldExample(const std::string& path, std::string* error) {
  FieldOptions field;
  field.sensors = 200;
  field.outlier_rate = 0.15;
  field.seed = 2016;
  const FieldProblem p = MakeFieldProblem(field);
  Eigen::MatrixXd values(p.inputs.rows(), 4);
  for (Eigen::Index i = 0; i < p.inputs.rows(); ++i)
    values.row(i) << p.inputs(i, 0), p.inputs(i, 1), p.outputs(i, 0), p.is_outlier[i] ? 1.0 : 0.0;
  return WriteCsv(path, {"x1", "x2", "y", "is_outlier"}, values, error);
}

}  // namespace levgp
