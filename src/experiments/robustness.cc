#include "levgp/experiments/robustness.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <random>
#include <set>
#include <utility>

#include "experiments/experiment_util.h"
#include "kernels/enum_names.h"
#include "levgp/io/dataset_io.h"
#include "levgp/model/learner.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {

namespace {

constexpr double kFlagBelow = 0.5;  // Detection: leverage below this flags a sample.
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kMaxRate = 0.5;

// Spikes: |offset| ~ U[5, 50] natural sd; shift and blobs: U[3, 15].
constexpr double kSpikeLow = 5.0, kSpikeHigh = 50.0;
constexpr double kShiftLow = 3.0, kShiftHigh = 15.0;
constexpr int kBlobMin = 5, kBlobMax = 20;

double PopulationSd(const Eigen::VectorXd& values) {
  if (values.size() == 0) return 0.0;
  const double mean = values.mean();
  return std::sqrt((values.array() - mean).square().mean());
}

// Same scaling as LoadRealField: one offset per axis, one common scale into the unit square.
Eigen::MatrixXd ToUnitSquare(const Eigen::MatrixXd& points) {
  const Eigen::RowVectorXd lo = points.colwise().minCoeff();
  const double scale = (points.colwise().maxCoeff() - lo).maxCoeff();
  return ((points.rowwise() - lo) / scale).eval();
}

bool LoadPm10(const std::string& datasets_dir, RealFieldData* data, std::string* error) {
  Table table;
  Eigen::MatrixXd values;
  const std::string path = datasets_dir + "/" + kPm10File;
  if (!ReadCsv(path, &table, error) ||
      !SelectColumns(table, {"x_utm32", "y_utm32", "PM10"}, &values, error))
    return false;
  if (values.rows() < 10) {
    *error = path + ": fewer than 10 stations";
    return false;
  }
  *data = RealFieldData();
  data->field = RealField::kNone;
  data->variable = "PM10";
  data->pool_inputs = ToUnitSquare(values.leftCols(2));
  const Eigen::VectorXd pm10 = values.col(2);
  const double sd = PopulationSd(pm10);
  data->pool_values = (pm10.array() - pm10.mean()) / sd;
  return true;
}

// Median over (up to) 200 seeded sites of the distance to their nearest other site.
double MedianNearestDistance(const Eigen::MatrixXd& sites, std::mt19937_64* engine) {
  const int count = static_cast<int>(sites.rows());
  if (count < 2) return 0.0;
  std::uniform_int_distribution<int> any(0, count - 1);
  const int probes = std::min(count, 200);
  std::vector<double> nearest;
  for (int p = 0; p < probes; ++p) {
    const int i = probes == count ? p : any(*engine);
    double best = std::numeric_limits<double>::infinity();
    for (int j = 0; j < count; ++j)
      if (j != i) best = std::min(best, (sites.row(j) - sites.row(i)).squaredNorm());
    nearest.push_back(std::sqrt(best));
  }
  std::nth_element(nearest.begin(), nearest.begin() + nearest.size() / 2, nearest.end());
  return nearest[nearest.size() / 2];
}

CleanProblem MakeRealClean(const RealFieldData& real, int sensors, std::uint64_t seed) {
  std::mt19937_64 seeds(seed);
  std::mt19937_64 split(seeds()), draw(seeds()), jitter(seeds()), readings(seeds());
  const int pool = static_cast<int>(real.pool_inputs.rows());
  std::vector<int> sites(pool);
  std::iota(sites.begin(), sites.end(), 0);
  CleanProblem clean;
  FieldProblem& p = clean.problem;
  if (real.reference_inputs.rows() > 0) {
    p.grid_inputs = real.reference_inputs;
    p.grid_truth = real.reference_values;
  } else {
    // A held-out third of the sites is the reference, in pool order.
    std::shuffle(sites.begin(), sites.end(), split);
    const int held = static_cast<int>(std::lround(pool / 3.0));
    std::vector<int> reference(sites.begin(), sites.begin() + held);
    sites.erase(sites.begin(), sites.begin() + held);
    std::sort(reference.begin(), reference.end());
    std::sort(sites.begin(), sites.end());
    p.grid_inputs.resize(held, 2);
    p.grid_truth.resize(held);
    for (int k = 0; k < held; ++k) {
      p.grid_inputs.row(k) = real.pool_inputs.row(reference[k]);
      p.grid_truth[k] = real.pool_values[reference[k]];
    }
  }
  const int available = static_cast<int>(sites.size());
  const int distinct = std::min(sensors, available);
  // Partial Fisher-Yates: the first `distinct` of `sites` are the sensors' sites.
  for (int i = 0; i < distinct; ++i) {
    std::uniform_int_distribution<int> pick(i, available - 1);
    std::swap(sites[i], sites[pick(draw)]);
  }
  double jitter_sd = 0.0;
  if (sensors > available) {
    Eigen::MatrixXd site_inputs(available, 2);
    for (int k = 0; k < available; ++k) site_inputs.row(k) = real.pool_inputs.row(sites[k]);
    jitter_sd = kReplicaJitter * MedianNearestDistance(site_inputs, &jitter);
  }
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_int_distribution<int> any(0, pool - 1);
  p.inputs.resize(sensors, 2);
  p.outputs.resize(sensors, 1);
  p.is_outlier.assign(sensors, false);
  clean.field_readings.resize(sensors);
  clean.distinct_sites = distinct;
  for (int i = 0; i < sensors; ++i) {
    const int at = sites[i % distinct];
    p.inputs.row(i) = real.pool_inputs.row(at);
    if (i >= distinct) {
      p.inputs(i, 0) += jitter_sd * normal(jitter);
      p.inputs(i, 1) += jitter_sd * normal(jitter);
    }
    p.outputs(i, 0) = real.pool_values[at];
    int read = at;
    while (read == at && pool > 1) read = any(readings);
    clean.field_readings[i] = real.pool_values[read];
  }
  return clean;
}

constexpr internal::EnumName<Contamination> kContaminationNames[] = {
    {Contamination::kNone, "none"},     {Contamination::kField, "field"},
    {Contamination::kSpikes, "spikes"}, {Contamination::kShift, "shift"},
    {Contamination::kBlobs, "blobs"},
};
}  // namespace

const char* ToString(Contamination type) { return internal::NameOf(kContaminationNames, type); }

std::vector<Contamination> AllContaminations() {
  return {Contamination::kNone, Contamination::kField, Contamination::kSpikes,
          Contamination::kShift, Contamination::kBlobs};
}

bool FromString(const std::string& text, Contamination* type) {
  return internal::ValueOf(kContaminationNames, text, type);
}

namespace {
constexpr internal::EnumName<BatteryDataset> kBatteryDatasetNames[] = {
    {BatteryDataset::kSynthetic, "synthetic"}, {BatteryDataset::kMeuse, "meuse"},
    {BatteryDataset::kJura, "jura"},           {BatteryDataset::kWalker, "walker"},
    {BatteryDataset::kPm10, "pm10"},
};
}  // namespace

const char* ToString(BatteryDataset dataset) {
  return internal::NameOf(kBatteryDatasetNames, dataset);
}

std::vector<BatteryDataset> AllBatteryDatasets() {
  return {BatteryDataset::kSynthetic, BatteryDataset::kMeuse, BatteryDataset::kJura,
          BatteryDataset::kWalker, BatteryDataset::kPm10};
}

bool FromString(const std::string& text, BatteryDataset* dataset) {
  return internal::ValueOf(kBatteryDatasetNames, text, dataset);
}

bool LoadBatteryData(BatteryDataset dataset, const std::string& datasets_dir, BatteryData* data,
                     std::string* error) {
  const FieldOptions field = data->field;
  *data = BatteryData();
  data->dataset = dataset;
  data->field = field;
  switch (dataset) {
    case BatteryDataset::kSynthetic:
      return true;
    case BatteryDataset::kMeuse:
      return LoadRealField(RealField::kMeuse, datasets_dir, &data->real, error);
    case BatteryDataset::kJura:
      return LoadRealField(RealField::kJura, datasets_dir, &data->real, error);
    case BatteryDataset::kWalker:
      return LoadRealField(RealField::kWalker, datasets_dir, &data->real, error);
    case BatteryDataset::kPm10:
      return LoadPm10(datasets_dir, &data->real, error);
  }
  *error = "unknown data set";
  return false;
}

CleanProblem MakeCleanProblem(const BatteryData& data, int sensors, std::uint64_t seed) {
  if (data.dataset != BatteryDataset::kSynthetic) return MakeRealClean(data.real, sensors, seed);
  // MakeFieldProblem draws locations, fields and noise from streams independent of the outlier
  // rate: at rate 1 every sensor reads the outlier field, at the same places with the same noise.
  FieldOptions field = data.field;
  field.sensors = sensors;
  field.seed = seed;
  field.outlier_rate = 0.0;
  CleanProblem clean;
  clean.problem = MakeFieldProblem(field);
  field.outlier_rate = 1.0;
  clean.field_readings = MakeFieldProblem(field).outputs.col(0);
  clean.distinct_sites = sensors;
  return clean;
}

ContaminatedProblem Contaminate(const CleanProblem& clean, Contamination type, double rate,
                                std::uint64_t seed) {
  ContaminatedProblem c;
  c.problem = clean.problem;
  FieldProblem& p = c.problem;
  const int n = static_cast<int>(p.inputs.rows());
  p.is_outlier.assign(n, false);
  c.offset = Eigen::VectorXd::Zero(n);
  c.blob.assign(n, -1);
  c.natural_sd = PopulationSd(clean.problem.outputs.col(0));
  const int count =
      type == Contamination::kNone ? 0 : std::min(n, static_cast<int>(std::lround(rate * n)));
  c.contaminated = count;
  if (count == 0) return c;
  std::mt19937_64 seeds(seed);
  std::mt19937_64 choice(seeds()), magnitude(seeds()), sign(seeds());
  std::bernoulli_distribution positive(0.5);
  const double sd = c.natural_sd;
  if (type == Contamination::kBlobs) {
    int remaining = count, id = 0;
    std::uniform_int_distribution<int> size(kBlobMin, kBlobMax);
    std::uniform_real_distribution<double> shift(kShiftLow, kShiftHigh);
    std::vector<std::pair<double, int>> by_distance;
    while (remaining > 0) {
      std::vector<int> free;
      for (int i = 0; i < n; ++i)
        if (!p.is_outlier[i]) free.push_back(i);
      std::uniform_int_distribution<int> pick(0, static_cast<int>(free.size()) - 1);
      const int centre = free[pick(choice)];
      const int members = std::min(size(choice), remaining);
      by_distance.clear();
      for (int i : free)
        by_distance.emplace_back((p.inputs.row(i) - p.inputs.row(centre)).squaredNorm(), i);
      // Ties (replicas, equal distances) broken by index, so the blob is deterministic.
      std::partial_sort(by_distance.begin(), by_distance.begin() + members, by_distance.end());
      const double offset = (positive(sign) ? 1.0 : -1.0) * shift(magnitude) * sd;
      for (int k = 0; k < members; ++k) {
        const int i = by_distance[k].second;
        p.is_outlier[i] = true;
        c.offset[i] = offset;
        c.blob[i] = id;
      }
      remaining -= members;
      ++id;
    }
  } else {
    std::vector<int> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), choice);
    std::uniform_real_distribution<double> spike(kSpikeLow, kSpikeHigh);
    std::uniform_real_distribution<double> shift(kShiftLow, kShiftHigh);
    for (int k = 0; k < count; ++k) {
      const int i = order[k];
      p.is_outlier[i] = true;
      switch (type) {
        case Contamination::kField:
          c.offset[i] = clean.field_readings[i] - clean.problem.outputs(i, 0);
          break;
        case Contamination::kSpikes:
          c.offset[i] = (positive(sign) ? 1.0 : -1.0) * spike(magnitude) * sd;
          break;
        case Contamination::kShift:
          c.offset[i] = -shift(magnitude) * sd;
          break;
        default:
          break;
      }
    }
  }
  for (int i = 0; i < n; ++i)
    if (p.is_outlier[i]) p.outputs(i, 0) = clean.problem.outputs(i, 0) + c.offset[i];
  return c;
}

std::vector<std::string> DefaultRobustnessMethods() {
  return {"RLfD-bin", "LfD-GP", "LfD-Ref", "LfD-RGP", "LfD-Trim", "RRP"};
}

std::vector<std::string> RobustnessMetricNames() {
  return {"rmse", "ratio_plain", "ratio_clean", "recall", "precision", "false_alarm", "seconds"};
}

bool RobustnessOptions::IsValid(std::string* error) const {
  if (!internal::CheckRunsAndRates(runs, rates, error)) return false;
  for (double rate : rates) {
    if (!(rate < kMaxRate)) {
      *error = "rates must lie in [0, 0.5), got " + FormatDouble(rate);
      return false;
    }
  }
  if (datasets.empty()) {
    *error = "datasets is empty";
    return false;
  }
  if (types.empty()) {
    *error = "types is empty";
    return false;
  }
  if (std::set<BatteryDataset>(datasets.begin(), datasets.end()).size() != datasets.size()) {
    *error = "datasets lists a data set twice";
    return false;
  }
  if (std::set<Contamination>(types.begin(), types.end()).size() != types.size()) {
    *error = "types lists a type twice";
    return false;
  }
  if (std::set<double>(rates.begin(), rates.end()).size() != rates.size()) {
    *error = "rates lists a rate twice";
    return false;
  }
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
  if (std::set<std::string>(methods.begin(), methods.end()).size() != methods.size()) {
    *error = "methods lists a method twice";
    return false;
  }
  return true;
}

namespace {

struct Cell {
  Contamination type;
  double rate;
};

// The clean cell once (when asked for by type or rate), then every contaminating type at every
// positive rate.
std::vector<Cell> CellsOf(const RobustnessOptions& options) {
  std::vector<Cell> cells;
  const bool none = std::find(options.types.begin(), options.types.end(), Contamination::kNone) !=
                    options.types.end();
  const bool zero =
      std::find(options.rates.begin(), options.rates.end(), 0.0) != options.rates.end();
  if (none || zero) cells.push_back({Contamination::kNone, 0.0});
  for (Contamination type : options.types) {
    if (type == Contamination::kNone) continue;
    for (double rate : options.rates)
      if (rate > 0.0) cells.push_back({type, rate});
  }
  return cells;
}

// Fits one method; LfD-Ref fits the clean samples only and reports the oracle's flags.
void FitOne(const std::string& method, const FieldProblem& problem, const LearnerOptions& options,
            RobustnessRecord* record) {
  const int n = static_cast<int>(problem.inputs.rows());
  std::string error;
  Eigen::VectorXd mean, leverage;
  if (!internal::FitAndPredictField(method, problem, options, &mean, &leverage, &record->seconds,
                                    &error)) {
    record->success = false;
    record->error = error;
    return;
  }
  record->success = true;
  record->rmse = Rmse(mean, problem.grid_truth);
  DetectionScores(leverage, problem.is_outlier, kFlagBelow, &record->recall, &record->precision);
  int clean = 0, false_alarms = 0;
  for (int i = 0; i < n; ++i) {
    if (problem.is_outlier[i]) continue;
    ++clean;
    if (leverage[i] < kFlagBelow) ++false_alarms;
  }
  record->false_alarm = clean > 0 ? static_cast<double>(false_alarms) / clean : 0.0;
}

std::vector<double> MetricsOf(const RobustnessRecord& r) {
  return {r.rmse, r.ratio_plain, r.ratio_clean, r.recall, r.precision, r.false_alarm, r.seconds};
}

bool WriteOutputs(const std::string& dir, const RobustnessResult& result, std::string* error) {
  const std::vector<std::string> metrics = RobustnessMetricNames();
  std::string runs =
      "dataset,type,rate,run,method,sensors,distinct_sites,contaminated,natural_sd,success";
  for (const std::string& m : metrics) runs += "," + m;
  runs += "\n";
  for (const RobustnessRecord& r : result.records) {
    internal::CsvLine line;
    line.Add(ToString(r.dataset)).Add(ToString(r.type)).Add(r.rate).Add(r.run).Add(r.method);
    line.Add(r.sensors).Add(r.distinct_sites).Add(r.contaminated).Add(r.natural_sd);
    line.Add(r.success ? 1 : 0);
    for (double v : MetricsOf(r)) line.Add(r.success ? v : kNaN);
    runs += line.Text();
  }
  if (!WriteFileAtomically(dir + "/runs.csv", runs, error)) return false;
  std::string summary = "dataset,type,rate,method,runs,failures";
  for (const std::string& m : metrics) summary += "," + m + "_mean," + m + "_se";
  summary += "\n";
  for (const RobustnessSummaryRow& row : result.summary) {
    internal::CsvLine line;
    line.Add(ToString(row.dataset)).Add(ToString(row.type)).Add(row.rate).Add(row.method);
    line.Add(row.runs).Add(row.failures);
    for (size_t k = 0; k < metrics.size(); ++k) line.Add(row.mean[k]).Add(row.standard_error[k]);
    summary += line.Text();
  }
  if (!WriteFileAtomically(dir + "/summary.csv", summary, error)) return false;
  std::string notes;
  for (const std::string& note : result.notes) notes += note + "\n";
  return WriteFileAtomically(dir + "/notes.txt", notes, error);
}

}  // namespace

bool RunRobustnessExperiment(const RobustnessOptions& options, RobustnessResult* result,
                             std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  *result = RobustnessResult();
  if (!options.IsValid(error)) return false;
  std::vector<BatteryData> data(options.datasets.size());
  for (size_t d = 0; d < options.datasets.size(); ++d) {
    data[d].field = options.field;
    if (!LoadBatteryData(options.datasets[d], options.datasets_dir, &data[d], error)) return false;
  }
  const std::vector<std::string> requested =
      options.methods.empty() ? DefaultRobustnessMethods() : options.methods;
  const bool large = options.sensors > kScalableSensors;
  std::vector<std::string> scalable = ScalableLearnerNames();
  scalable.push_back("LfD-Ref");  // LfD-GP on the clean samples: scales as LfD-GP does.
  for (const std::string& m : requested) {
    if (large && std::find(scalable.begin(), scalable.end(), m) == scalable.end()) {
      result->notes.push_back(m + ": skipped, its fit does not scale to " +
                              std::to_string(options.sensors) + " sensors");
      continue;
    }
    result->methods.push_back(m);
  }
  if (result->methods.empty()) {
    *error = "no method left to run";
    return false;
  }
  const auto find_method = [&](const char* name) {
    const auto it = std::find(result->methods.begin(), result->methods.end(), name);
    return it == result->methods.end() ? -1 : static_cast<int>(it - result->methods.begin());
  };
  const int plain = find_method("LfD-GP"), oracle = find_method("LfD-Ref");
  if (plain < 0) result->notes.push_back("ratio_plain is NaN: LfD-GP is not among the methods");
  if (oracle < 0) result->notes.push_back("ratio_clean is NaN: LfD-Ref is not among the methods");

  LearnerOptions learner_options;
  learner_options.threads = 1;
  learner_options.should_stop = options.should_stop;
  const std::string kernel =
      options.kernel == "auto" ? (large ? "wendland" : "se") : options.kernel;
  learner_options.kernel = kernel == "se" ? KernelType::kSquaredExponential : KernelType::kWendland;
  if (kernel == "wendland") learner_options.hyperparameters = Kernel::Wendland(1.0, 0.1, 0.01);

  const std::vector<Cell> cells = CellsOf(options);
  const int datasets = static_cast<int>(options.datasets.size());
  const int num_cells = static_cast<int>(cells.size());
  const int methods = static_cast<int>(result->methods.size());
  const int tasks = datasets * num_cells * options.runs;
  std::vector<std::vector<RobustnessRecord>> outputs(tasks);
  internal::Progress progress("robustness", tasks, options.progress);
  const auto task = [&](int t) {
    const int d = t / (num_cells * options.runs);
    const int c = (t / options.runs) % num_cells;
    const int run = t % options.runs;
    const BatteryDataset dataset = options.datasets[d];
    const Cell& cell = cells[c];
    // Seeds from the data set's and type's ids and the rate's value, not their list positions, so
    // that a cell gives the same numbers whichever other cells are run with it.
    const std::uint64_t run_seed = RunSeed(options.seed, static_cast<int>(dataset), run);
    const std::uint64_t cell_seed = RunSeed(run_seed, static_cast<int>(cell.type),
                                            static_cast<int>(std::lround(cell.rate * 1e6)));
    const CleanProblem clean = MakeCleanProblem(data[d], options.sensors, run_seed);
    const ContaminatedProblem contaminated = Contaminate(clean, cell.type, cell.rate, cell_seed);
    LearnerOptions run_options = learner_options;
    run_options.seed = cell_seed;
    if (!options.fit_hyperparameters) {
      run_options.fit_hyperparameters = false;
      run_options.hyperparameters = InitialKernel(run_options.kernel, contaminated.problem.inputs,
                                                  contaminated.problem.outputs);
    }
    std::vector<RobustnessRecord>& records = outputs[t];
    records.resize(methods);
    for (int m = 0; m < methods; ++m) {
      RobustnessRecord& record = records[m];
      record.dataset = dataset;
      record.type = cell.type;
      record.rate = cell.rate;
      record.run = run;
      record.method = result->methods[m];
      record.sensors = options.sensors;
      record.distinct_sites = clean.distinct_sites;
      record.contaminated = contaminated.contaminated;
      record.natural_sd = contaminated.natural_sd;
      try {
        FitOne(record.method, contaminated.problem, run_options, &record);
      } catch (const std::exception& e) {
        record.success = false;
        record.error = std::string("exception: ") + e.what();
      }
    }
    const auto ratio = [&](const RobustnessRecord& record, int to) {
      if (to < 0 || !record.success || !records[to].success || !(records[to].rmse > 0.0))
        return kNaN;
      return record.rmse / records[to].rmse;
    };
    for (RobustnessRecord& record : records) {
      record.ratio_plain = ratio(record, plain);
      record.ratio_clean = ratio(record, oracle);
    }
    progress.Done();
  };
  if (!internal::ParallelFor(tasks, options.threads, task, error, options.should_stop))
    return false;

  for (const auto& records : outputs)
    for (const RobustnessRecord& record : records) result->records.push_back(record);
  const int metrics = static_cast<int>(RobustnessMetricNames().size());
  for (int d = 0; d < datasets; ++d) {
    for (int c = 0; c < num_cells; ++c) {
      for (int m = 0; m < methods; ++m) {
        RobustnessSummaryRow row;
        row.dataset = options.datasets[d];
        row.type = cells[c].type;
        row.rate = cells[c].rate;
        row.method = result->methods[m];
        std::vector<std::vector<double>> values(metrics);
        for (int run = 0; run < options.runs; ++run) {
          const RobustnessRecord& rec = outputs[(d * num_cells + c) * options.runs + run][m];
          if (!rec.success) {
            ++row.failures;
            continue;
          }
          ++row.runs;
          const std::vector<double> metric = MetricsOf(rec);
          for (int k = 0; k < metrics; ++k)
            if (std::isfinite(metric[k])) values[k].push_back(metric[k]);
        }
        row.mean.resize(metrics);
        row.standard_error.resize(metrics);
        for (int k = 0; k < metrics; ++k)
          MeanAndStandardError(values[k], &row.mean[k], &row.standard_error[k]);
        result->summary.push_back(row);
      }
    }
  }
  std::set<std::string> reported;
  for (const RobustnessRecord& record : result->records) {
    if (!record.success && reported.insert(record.method).second)
      result->notes.push_back(record.method + ": failed on " + ToString(record.dataset) + " " +
                              ToString(record.type) + " rate " + FormatDouble(record.rate) +
                              " run " + std::to_string(record.run) + ": " + record.error);
  }
  result->seconds = internal::SecondsSince(start);
  if (!options.out_dir.empty() && !WriteOutputs(options.out_dir, *result, error)) return false;
  return true;
}

}  // namespace levgp
