// levgp experiment field|navigation: the paper's two experiments (docs/experiments.md); robustness:
// the contamination battery (include/levgp/experiments/robustness.h).
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "commands.h"
#include "levgp/experiments/field_experiment.h"
#include "levgp/experiments/navigation.h"
#include "levgp/experiments/robustness.h"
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

// --datasets / --types: names from a fixed list, each parsed by FromString.
template <typename T>
bool ParseNames(const std::string& flag, const std::string& text, const std::vector<T>& all,
                std::vector<T>* values, std::string* error) {
  if (text.empty() || text == "all") {
    *values = all;
    return true;
  }
  values->clear();
  for (const std::string& item : SplitList(text)) {
    T value;
    if (!FromString(item, &value)) {
      std::string list;
      for (T known : all) list += std::string(list.empty() ? "" : ", ") + ToString(known);
      *error = flag + ": unknown name '" + item + "' (known: " + list + ")";
      return false;
    }
    values->push_back(value);
  }
  return true;
}

bool ParseBatteryRates(const std::string& text, std::vector<double>* rates, std::string* error) {
  rates->clear();
  for (const std::string& item : SplitList(text)) {
    size_t used = 0;
    double rate = 0.0;
    try {
      rate = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (item.empty() || used != item.size()) {
      *error = "--rates: '" + item + "' is not a number";
      return false;
    }
    if (!(rate >= 0.0 && rate < 0.5)) {
      *error = "--rates: " + item + " is not in [0, 0.5)";
      return false;
    }
    rates->push_back(rate);
  }
  if (rates->empty()) {
    *error = "--rates is empty";
    return false;
  }
  return true;
}

// A failed run: exit 130 when a signal stopped it, removing the --out directory if this command
// made it (it is still empty: the experiments write their files only after the last run).
int RunFailed(const ExperimentArgs& args, bool out_existed, const std::string& error) {
  if (!Interrupted()) return Fail(kExitFailure, error);
  if (!out_existed && !args.out.empty()) {
    std::error_code ec;
    std::filesystem::remove(args.out, ec);  // only if empty
  }
  return Fail(kExitInterrupted, "interrupted: no results written");
}

bool Exists(const std::string& path) {
  std::error_code ec;
  return !path.empty() && std::filesystem::exists(path, ec);
}

int RunRobustness(const ExperimentArgs& args) {
  std::string error;
  RobustnessOptions options;
  if (!args.real.empty()) return Fail(kExitUsage, "--real: use --datasets for robustness");
  if (!args.outlier_rates.empty())
    return Fail(kExitUsage, "--outlier-rates: use --rates for robustness");
  if (!ParseNames("--datasets", args.datasets, AllBatteryDatasets(), &options.datasets, &error) ||
      !ParseNames("--types", args.types, AllContaminations(), &options.types, &error) ||
      (!args.rates.empty() && !ParseBatteryRates(args.rates, &options.rates, &error)) ||
      !ParseMethods(args.methods, &options.methods, &error))
    return Fail(kExitUsage, error);
  if (args.runs > 0) options.runs = args.runs;
  if (args.n > 0) options.sensors = args.n;
  options.kernel = args.kernel;
  options.fit_hyperparameters = !args.fixed_hyper;
  options.threads = args.threads;
  options.seed = args.seed;
  options.out_dir = args.out;
  options.datasets_dir = args.datasets_dir;
  options.progress = !args.quiet;
  options.should_stop = &Interrupted;
  if (!options.IsValid(&error)) return Fail(kExitUsage, error);
  const bool out_existed = Exists(args.out);
  if (!PrepareOutDir(args.out, &error)) return Fail(kExitUsage, error);
  RobustnessResult result;
  const InterruptScope interrupt_scope;
  if (!RunRobustnessExperiment(options, &result, &error))
    return RunFailed(args, out_existed, error);
  for (const std::string& note : result.notes) Warn(note);
  // Columns: rmse, ratio_plain, ratio_clean, recall, precision, false_alarm, seconds.
  std::printf("%-9s %-6s %5s %-9s %4s %15s %7s %7s %6s %6s %6s %7s\n", "dataset", "type", "rate",
              "method", "runs", "rmse", "/plain", "/clean", "recall", "prec", "false", "seconds");
  for (const RobustnessSummaryRow& r : result.summary) {
    std::printf("%-9s %-6s %5.2f %-9s %4d %7.4f±%.4f %7.3f %7.3f %6.3f %6.3f %6.3f %7.3f\n",
                ToString(r.dataset), ToString(r.type), r.rate, r.method.c_str(), r.runs, r.mean[0],
                r.standard_error[0], r.mean[1], r.mean[2], r.mean[3], r.mean[4], r.mean[5],
                r.mean[6]);
  }
  std::printf("%zu fits in %.1f s%s%s\n", result.records.size(), result.seconds,
              args.out.empty() ? "" : ", results in ", args.out.c_str());
  return kExitSuccess;
}

}  // namespace

int RunExperiment(const ExperimentArgs& args) {
  std::string error;
  if (!args.export_example.empty()) {
    if (!WriteFieldExample(args.export_example, &error)) return Fail(kExitFailure, error);
    std::printf("wrote %s\n", args.export_example.c_str());
    return kExitSuccess;
  }
  if ((args.isotropic || !args.outlier_kinds.empty() || args.taper_neighbours > 0.0) &&
      args.kind != "navigation") {
    return Fail(kExitUsage,
                "--isotropic, --outlier-kinds and --taper-neighbours apply to the navigation "
                "experiment only");
  }
  if (args.kind == "robustness") return RunRobustness(args);
  if (args.kind != "field" && args.kind != "navigation")
    return Fail(kExitUsage, "experiment must be 'field', 'navigation' or 'robustness', got '" +
                                args.kind + "'");
  if (!args.datasets.empty() || !args.types.empty() || !args.rates.empty())
    return Fail(kExitUsage, "--datasets, --types and --rates apply to robustness only");
  std::vector<double> rates;
  std::vector<std::string> methods;
  if (!args.outlier_rates.empty() && !ParseRates(args.outlier_rates, &rates, &error))
    return Fail(kExitUsage, error);
  if (!ParseMethods(args.methods, &methods, &error)) return Fail(kExitUsage, error);

  // The --out directory is made only once the options hold: a refused command leaves nothing.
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
    options.should_stop = &Interrupted;
    if (!options.IsValid(&error)) return Fail(kExitUsage, error);
    const bool out_existed = Exists(args.out);
    if (!PrepareOutDir(args.out, &error)) return Fail(kExitUsage, error);
    FieldExperimentResult result;
    const InterruptScope interrupt_scope;
    if (!RunFieldExperiment(options, &result, &error)) return RunFailed(args, out_existed, error);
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
  options.ard = !args.isotropic;
  if (args.taper_neighbours > 0.0) options.full_scale.taper_neighbours = args.taper_neighbours;
  FromString(args.solver, &options.solver);  // CLI11 has checked the spelling
  if (!args.outlier_kinds.empty()) {
    options.problem.outlier_kinds.clear();
    for (const std::string& item : SplitList(args.outlier_kinds)) {
      DemonstrationFault fault;
      if (!DemonstrationFaultFromString(item, &fault))
        return Fail(kExitUsage,
                    "--outlier-kinds: unknown kind '" + item + "' (other-map, novice, adversary)");
      options.problem.outlier_kinds.push_back(fault);
    }
    if (options.problem.outlier_kinds.empty())
      return Fail(kExitUsage, "--outlier-kinds: no kind given");
  }
  if (!args.real.empty()) return Fail(kExitUsage, "--real applies to the field experiment only");
  options.should_stop = &Interrupted;
  if (!options.IsValid(&error)) return Fail(kExitUsage, error);
  const bool out_existed = Exists(args.out);
  if (!PrepareOutDir(args.out, &error)) return Fail(kExitUsage, error);
  NavigationExperimentResult result;
  const InterruptScope interrupt_scope;
  if (!RunNavigationExperiment(options, &result, &error))
    return RunFailed(args, out_existed, error);
  for (const std::string& note : result.notes) Warn(note);
  PrintSummary(result.summary, "reward");
  std::printf("%zu fits in %.1f s%s%s\n", result.records.size(), result.seconds,
              args.out.empty() ? "" : ", results in ", args.out.c_str());
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
