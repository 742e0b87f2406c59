// levgp experiment field|navigation: the paper's two experiments (docs/experiments.md).
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "commands.h"
#include "levgp/experiments/field_experiment.h"
#include "levgp/experiments/navigation.h"
#include "levgp/model/learner.h"

namespace levgp {
namespace cli {
namespace {

bool ParseRates(const std::string& text, std::vector<double>* rates, std::string* error) {
  rates->clear();
  for (const std::string& item : SplitList(text)) {
    try {
      size_t used = 0;
      const double rate = std::stod(item, &used);
      if (used != item.size()) throw std::invalid_argument(item);
      if (!(rate >= 0.0 && rate < 1.0)) {
        *error = "--outlier-rates: " + item + " is not in [0, 1)";
        return false;
      }
      rates->push_back(rate);
    } catch (const std::exception&) {
      *error = "--outlier-rates: '" + item + "' is not a number";
      return false;
    }
  }
  if (rates->empty()) {
    *error = "--outlier-rates is empty";
    return false;
  }
  return true;
}

bool ParseMethods(const std::string& text, std::vector<std::string>* methods, std::string* error) {
  methods->clear();
  if (text.empty() || text == "all") return true;
  const std::vector<std::string> known = LearnerNames();
  for (const std::string& item : SplitList(text)) {
    bool found = false;
    for (const std::string& name : known) found = found || name == item;
    if (!found) {
      std::string list;
      for (const std::string& name : known) list += (list.empty() ? "" : ", ") + name;
      *error = "--methods: unknown method '" + item + "' (known: " + list + ")";
      return false;
    }
    methods->push_back(item);
  }
  return true;
}

void PrintSummary(const std::vector<SummaryRow>& rows, const char* first_metric) {
  std::printf("%-10s %6s %5s %12s %9s %8s %9s %9s\n", "method", "rate", "runs", first_metric,
              "sparsity", "recall", "precision", "seconds");
  for (const SummaryRow& r : rows) {
    std::printf("%-10s %6.2f %5d %7.4f±%.4f %9.3f %8.3f %9.3f %9.3f\n", r.method.c_str(),
                r.outlier_rate, r.runs, r.mean[0], r.standard_error[0], r.mean[1], r.mean[2],
                r.mean[3], r.mean[4]);
  }
}

bool PrepareOutDir(const std::string& dir, std::string* error) {
  if (dir.empty()) return true;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) {
    *error = "cannot create --out directory '" + dir + "': " + ec.message();
    return false;
  }
  return CheckWritable(dir + "/runs.csv", error);
}

}  // namespace

int RunExperiment(const ExperimentArgs& args) {
  std::string error;
  if (!args.export_example.empty()) {
    if (!WriteFieldExample(args.export_example, &error)) return Fail(kExitFailure, error);
    std::printf("wrote %s\n", args.export_example.c_str());
    return kExitSuccess;
  }
  if (args.kind != "field" && args.kind != "navigation")
    return Fail(kExitUsage, "experiment must be 'field' or 'navigation', got '" + args.kind + "'");
  std::vector<double> rates;
  std::vector<std::string> methods;
  if (!args.outlier_rates.empty() && !ParseRates(args.outlier_rates, &rates, &error))
    return Fail(kExitUsage, error);
  if (!ParseMethods(args.methods, &methods, &error)) return Fail(kExitUsage, error);
  if (!PrepareOutDir(args.out, &error)) return Fail(kExitUsage, error);

  if (args.kind == "field") {
    FieldExperimentOptions options;
    if (args.runs > 0) options.runs = args.runs;
    if (args.n > 0) options.sensors = args.n;
    if (!rates.empty()) options.outlier_rates = rates;
    options.methods = methods;
    options.kernel = args.kernel;
    options.fit_hyperparameters = !args.fixed_hyper;
    options.threads = args.threads;
    options.seed = args.seed;
    options.out_dir = args.out;
    options.datasets_dir = args.datasets_dir;
    options.progress = !args.quiet;
    if (!args.real.empty() && !FromString(args.real, &options.real))
      return Fail(kExitUsage, "--real must be walker, jura or meuse, got '" + args.real + "'");
    if (!options.IsValid(&error)) return Fail(kExitUsage, error);
    FieldExperimentResult result;
    if (!RunFieldExperiment(options, &result, &error)) return Fail(kExitFailure, error);
    for (const std::string& note : result.notes) Warn(note);
    PrintSummary(result.summary, "rmse");
    std::printf("%zu fits in %.1f s%s%s\n", result.records.size(), result.seconds,
                args.out.empty() ? "" : ", results in ", args.out.c_str());
    return kExitSuccess;
  }
  NavigationExperimentOptions options;
  if (args.runs > 0) options.runs = args.runs;
  if (args.n > 0) options.problem.trajectories = args.n;
  if (!rates.empty()) options.outlier_rates = rates;
  options.methods = methods;
  options.threads = args.threads;
  options.seed = args.seed;
  options.out_dir = args.out;
  options.progress = !args.quiet;
  if (!args.real.empty()) return Fail(kExitUsage, "--real applies to the field experiment only");
  if (!options.IsValid(&error)) return Fail(kExitUsage, error);
  NavigationExperimentResult result;
  if (!RunNavigationExperiment(options, &result, &error)) return Fail(kExitFailure, error);
  for (const std::string& note : result.notes) Warn(note);
  PrintSummary(result.summary, "reward");
  std::printf("%zu fits in %.1f s%s%s\n", result.records.size(), result.seconds,
              args.out.empty() ? "" : ", results in ", args.out.c_str());
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
