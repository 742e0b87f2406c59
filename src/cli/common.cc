// Helpers shared by the subcommands: data loading, --hyper parsing, JSON reports.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <set>
#include <system_error>

#include "commands.h"  // Same directory: the CLI target sees only the public headers.

namespace levgp {
namespace cli {
namespace {

std::atomic<bool> interrupted{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler needs a lock-free flag");

extern "C" void OnInterrupt(int signal_number) {
  if (interrupted.exchange(true)) {
    ::signal(signal_number, SIG_DFL);
    ::raise(signal_number);
  }
}

}  // namespace

struct InterruptScope::Saved {
  struct sigaction old_int {};
  struct sigaction old_term {};
};

InterruptScope::InterruptScope() : saved_(new Saved) {
  interrupted = false;
  struct sigaction action {};
  action.sa_handler = &OnInterrupt;
  sigemptyset(&action.sa_mask);
  action.sa_flags = 0;
  ::sigaction(SIGINT, &action, &saved_->old_int);
  ::sigaction(SIGTERM, &action, &saved_->old_term);
}

InterruptScope::~InterruptScope() {
  ::sigaction(SIGINT, &saved_->old_int, nullptr);
  ::sigaction(SIGTERM, &saved_->old_term, nullptr);
  delete saved_;
}

bool Interrupted() { return interrupted.load(std::memory_order_relaxed); }

namespace {

std::string Trimmed(const std::string& text) {
  const size_t begin = text.find_first_not_of(" \t");
  if (begin == std::string::npos) return "";
  const size_t end = text.find_last_not_of(" \t");
  return text.substr(begin, end - begin + 1);
}

bool ParseStrictDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  const char* begin = text.data();
  const char* end = begin + text.size();
  if (*begin == '+') ++begin;
  const auto [ptr, ec] = std::from_chars(begin, end, *value);
  return ec == std::errc() && ptr == end;
}

bool ParseStrictInt(const std::string& text, int* value) {
  if (text.empty()) return false;
  const char* begin = text.data();
  const char* end = begin + text.size();
  const auto [ptr, ec] = std::from_chars(begin, end, *value);
  return ec == std::errc() && ptr == end;
}

bool ParseColumnList(const std::string& flag, const std::string& text,
                     std::vector<std::string>* names, std::string* error) {
  *names = SplitList(text);
  if (names->empty()) {
    *error = flag + ": no column names given";
    return false;
  }
  for (const std::string& name : *names) {
    if (name.empty()) {
      *error = flag + ": empty column name in '" + text + "'";
      return false;
    }
  }
  return true;
}

std::string Quote(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof(buffer), "\\u%04x", c);
          out += buffer;
        } else {
          out.push_back(c);
        }
    }
  }
  out.push_back('"');
  return out;
}

std::string Number(double value) {
  if (!std::isfinite(value)) return "null";
  return FormatDouble(value);
}

}  // namespace

bool HyperSpecNames(const std::string& spec, const std::string& key) {
  for (const std::string& item : SplitList(spec))
    if (Trimmed(item.substr(0, item.find('='))) == key) return true;
  return false;
}

bool ReadOnRanks(const DataArgs& args, const LoadedData& data, RankSamples* samples,
                 Eigen::VectorXd* leverage) {
  std::string error;
  if (!ReadCsvOnRanks({args.data, data.input_names, data.output_names, args.leverage_column},
                      samples, &error)) {
    // LoadData's prefix for the one column a flag names alone.
    const bool missing_leverage =
        !args.leverage_column.empty() &&
        error.find("no column '" + args.leverage_column + "'") != std::string::npos;
    Fail(kExitUsage, (missing_leverage ? "--leverage-column: " : "") + error);
    return false;
  }
  *leverage = GatherLeverage(*samples);
  return true;
}

bool LoadDataOnRanksOrHere(const DataArgs& args, long long min_samples, bool* on_ranks,
                           LoadedData* data, RankSamples* samples) {
  if (*on_ranks) {
    if (!ReadOnRanks(args, *data, samples, &data->leverage)) return false;
    if (samples->n >= std::max<long long>(min_samples, args.mumps_min_samples)) return true;
    // Small: MUMPS would hand it to CHOLMOD on rank 0 anyway (mumps_min_samples), which reads it.
    DropRankSamples(samples->handle);
    *samples = RankSamples();
    *on_ranks = false;
  }
  return LoadData(args, data);
}

int Fail(int code, const std::string& message) {
  std::cerr << "levgp: error: " << message << std::endl;
  return code;
}

void Warn(const std::string& message) { std::cerr << "levgp: warning: " << message << std::endl; }

bool ParseDataFlags(const DataArgs& args, LoadedData* data) {
  std::string error;
  if (args.kernel != "auto" &&
      !KernelFromName(args.kernel, &data->kernel_type, &data->kernel_smoothness)) {
    Fail(kExitUsage, "--kernel: unknown kernel '" + args.kernel +
                         "' (expected auto, se, matern12, matern32, matern52 or wendland)");
    return false;
  }
  if (!FromString(args.modulation, &data->modulation)) {
    Fail(kExitUsage,
         "--modulation: unknown modulation '" + args.modulation + "' (expected smooth or linear)");
    return false;
  }
  if (!FromString(args.solver, &data->solver)) {
    Fail(kExitUsage, "--solver: unknown solver '" + args.solver +
                         "' (expected dense, cholmod, full-scale, mumps, vecchia or auto)");
    return false;
  }
  if (!ParseColumnList("--inputs", args.inputs, &data->input_names, &error) ||
      !ParseColumnList("--outputs", args.outputs, &data->output_names, &error)) {
    Fail(kExitUsage, error);
    return false;
  }
  if (args.kernel == "auto") {
    // A global kernel at every size: dense while that is quick, beyond it the nearest-neighbour
    // model (the full-scale one with --tie-leverage-by; a compact kernel alone errs 3-5x the
    // exact GP on smooth fields;
    // docs/sparse_accuracy.md). SE to start, and the robust start keeps whichever of SE and the
    // Matern kernels its inliers find likeliest (rough fields: Walker Lake, docs/experiments.md).
    // A radius in --hyper or --solver cholmod ask for the compact kernel. --solver mumps does
    // not: under MPI the default model is the full-scale one, its sparse part on MUMPS.
    const bool radius = HyperSpecNames(args.hyper, "radius");
    const bool compact = radius || data->solver == SolverType::kCholmod;
    data->kernel_type = compact ? KernelType::kWendland : KernelType::kSquaredExponential;
    data->choose_kernel = !compact;
  }
  data->has_leverage = !args.leverage_column.empty();
  return true;
}

bool LoadData(const DataArgs& args, LoadedData* data) {
  if (!ParseDataFlags(args, data)) return false;
  std::string error;
  if (!ReadCsv(args.data, &data->table, &error) ||
      !SelectColumns(data->table, data->input_names, &data->inputs, &error) ||
      !SelectColumns(data->table, data->output_names, &data->outputs, &error)) {
    Fail(kExitUsage, error);
    return false;
  }
  const int n = data->table.num_rows();
  data->leverage = Eigen::VectorXd::Ones(n);
  if (data->has_leverage) {
    const int column = data->table.ColumnIndex(args.leverage_column);
    if (column < 0) {
      Eigen::MatrixXd unused;
      SelectColumns(data->table, {args.leverage_column}, &unused, &error);
      Fail(kExitUsage, "--leverage-column: " + error);
      return false;
    }
    if (!CheckLeverageRange(data->table, args.leverage_column, 2, &error)) {
      Fail(kExitUsage, error);
      return false;
    }
    data->leverage = data->table.values.col(column);
  }
  return true;
}

void ApplySolverFlags(const DataArgs& args, LikelihoodOptions* options) {
  options->full_scale.inducing_points = args.inducing;
  options->full_scale.taper_neighbours = args.taper_neighbours;
  options->mumps_min_samples = args.mumps_min_samples;
  options->probe_distance = args.probe_distance;
  options->parallel_analysis = args.parallel_analysis;
  options->vecchia.neighbours = args.neighbours;
  options->vecchia.prediction_neighbours = args.prediction_neighbours;
}

bool ApplyHyperSpec(const std::string& spec, bool require_all, Kernel* kernel, std::string* error) {
  const bool wendland = kernel->type() == KernelType::kWendland;
  const std::string scale_key = wendland ? "radius" : "l2";
  const std::string expected =
      wendland ? "g2, radius, w2 and optionally smoothness" : "g2, l2 and w2";
  std::set<std::string> seen;
  double signal_variance = kernel->signal_variance();
  double scale = wendland ? kernel->support_radius() : kernel->length_scale2();
  double noise_variance = kernel->noise_variance();
  int smoothness = kernel->smoothness();
  std::vector<double> input_scales = kernel->input_scales();
  for (const std::string& item : SplitList(spec)) {
    if (item.empty()) {
      *error = "--hyper: empty item in '" + spec + "' (expected KEY=VALUE,...)";
      return false;
    }
    const size_t equals = item.find('=');
    if (equals == std::string::npos) {
      *error = "--hyper: '" + item + "' is not KEY=VALUE";
      return false;
    }
    const std::string key = Trimmed(item.substr(0, equals));
    const std::string text = Trimmed(item.substr(equals + 1));
    if (!seen.insert(key).second) {
      *error = "--hyper: key '" + key + "' given twice";
      return false;
    }
    if (key == "smoothness" && wendland) {
      if (!ParseStrictInt(text, &smoothness) || smoothness < 0 || smoothness > 3) {
        *error = "--hyper: bad value '" + text + "' for 'smoothness' (expected an integer 0..3)";
        return false;
      }
      continue;
    }
    double* target = nullptr;
    int scale_index = -1;
    if (key.rfind("scale", 0) == 0 && ParseStrictInt(key.substr(5), &scale_index) &&
        scale_index >= 1 && scale_index <= static_cast<int>(input_scales.size())) {
      target = &input_scales[scale_index - 1];
    } else if (key == "g2") {
      target = &signal_variance;
    } else if (key == scale_key) {
      target = &scale;
    } else if (key == "w2") {
      target = &noise_variance;
    } else {
      *error = "--hyper: unknown key '" + key + "' for the " + kernel->Name() +
               " kernel (expected " + expected + ")";
      return false;
    }
    if (!ParseStrictDouble(text, target) || !std::isfinite(*target) || *target <= 0.0) {
      *error =
          "--hyper: bad value '" + text + "' for '" + key + "' (expected a positive finite number)";
      return false;
    }
  }
  if (require_all) {
    for (const std::string& key : {std::string("g2"), scale_key, std::string("w2")}) {
      if (seen.count(key) == 0) {
        *error = "--hyper: missing '" + key + "' (the " + kernel->Name() + " kernel needs " +
                 expected + ")";
        return false;
      }
    }
  }
  *kernel = Kernel::Of(kernel->type(), signal_variance, scale, noise_variance, smoothness);
  kernel->set_input_scales(input_scales);
  return true;
}

bool ParseMemoryLimit(const std::string& text_in, double* bytes, std::string* error) {
  const std::string text = Trimmed(text_in);
  if (text.empty()) {
    *bytes = 0.0;  // the library default
    return true;
  }
  if (text == "unlimited" || text == "none") {
    *bytes = std::numeric_limits<double>::infinity();
    return true;
  }
  size_t split = text.size();
  while (split > 0 && std::isalpha(static_cast<unsigned char>(text[split - 1]))) --split;
  std::string suffix = text.substr(split);
  for (char& c : suffix) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  double value = 0.0;
  double scale = 0.0;
  if (suffix.empty() || suffix == "B") {
    scale = 1.0;
  } else {
    const std::string units = "KMGTP";
    const size_t power = units.find(suffix[0]);
    const std::string rest = suffix.substr(1);
    if (power != std::string::npos && (rest.empty() || rest == "B" || rest == "IB"))
      scale = std::pow(1024.0, static_cast<double>(power + 1));
  }
  if (scale == 0.0 || !ParseStrictDouble(text.substr(0, split), &value) || !std::isfinite(value) ||
      value <= 0.0) {
    *error = "--max-memory: bad value '" + text +
             "' (expected a positive size such as 512M, 2G or 1.5GiB, or 'unlimited')";
    return false;
  }
  *bytes = value * scale;
  return true;
}

bool CheckWritable(const std::string& path, std::string* error) {
  const size_t slash = path.find_last_of('/');
  const std::string directory = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  if (::access(directory.c_str(), W_OK | X_OK) != 0) {
    *error = "cannot write '" + path + "': directory '" + directory +
             "' does not exist or is not writable";
    return false;
  }
  return true;
}

JsonObject& JsonObject::Add(const std::string& key, double value) {
  entries_.push_back({key, Number(value), {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, int value) {
  entries_.push_back({key, std::to_string(value), {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, long long value) {
  entries_.push_back({key, std::to_string(value), {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, bool value) {
  entries_.push_back({key, value ? "true" : "false", {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const char* value) {
  entries_.push_back({key, Quote(value), {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const std::string& value) {
  entries_.push_back({key, Quote(value), {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const Eigen::VectorXd& values) {
  std::string text = "[";
  for (Eigen::Index i = 0; i < values.size(); ++i) {
    if (i > 0) text += ", ";
    text += Number(values[i]);
  }
  entries_.push_back({key, text + "]", {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const std::vector<int>& values) {
  std::string text = "[";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i > 0) text += ", ";
    text += std::to_string(values[i]);
  }
  entries_.push_back({key, text + "]", {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const std::vector<std::string>& values) {
  std::string text = "[";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i > 0) text += ", ";
    text += Quote(values[i]);
  }
  entries_.push_back({key, text + "]", {}});
  return *this;
}

JsonObject& JsonObject::Add(const std::string& key, const JsonObject& object) {
  entries_.push_back({key, "", {object}});
  return *this;
}

std::string JsonObject::Dump(int indent) const {
  if (entries_.empty()) return "{}";
  const std::string pad(indent + 2, ' ');
  std::string text = "{\n";
  for (size_t i = 0; i < entries_.size(); ++i) {
    const Entry& entry = entries_[i];
    text += pad + Quote(entry.key) + ": ";
    text += entry.nested.empty() ? entry.value : entry.nested.front().Dump(indent + 2);
    text += i + 1 < entries_.size() ? ",\n" : "\n";
  }
  return text + std::string(indent, ' ') + "}";
}

JsonObject KernelLikelihoods(const RobustStart::Summary& robust) {
  JsonObject likelihoods;
  for (const auto& [name, lml] : robust.kernel_likelihoods) likelihoods.Add(name, lml);
  return likelihoods;
}

JsonObject VecchiaReport(const VecchiaFit::Summary& vecchia) {
  std::vector<int> flagged, changed;
  Eigen::VectorXd likelihood(static_cast<Eigen::Index>(vecchia.rounds.size()));
  Eigen::VectorXd scale(likelihood.size());
  for (size_t r = 0; r < vecchia.rounds.size(); ++r) {
    flagged.push_back(vecchia.rounds[r].flagged);
    changed.push_back(vecchia.rounds[r].changed);
    likelihood[static_cast<Eigen::Index>(r)] = vecchia.rounds[r].log_marginal_likelihood;
    scale[static_cast<Eigen::Index>(r)] = vecchia.rounds[r].residual_scale;
  }
  JsonObject kernels;
  for (const VecchiaFit::KernelScore& score : vecchia.kernel_scores) {
    JsonObject entry;
    entry.Add("log_marginal_likelihood", score.log_marginal_likelihood)
        .Add("cv_crps", score.crps)
        .Add("cv_rmse", score.rmse);
    kernels.Add(score.name, entry);
  }
  int evaluations = 0;
  for (const HyperparameterFit::Summary& fit : vecchia.hyperparameters)
    evaluations += fit.evaluations;
  JsonObject report;
  report.Add("steps_flagged", flagged)
      .Add("steps_changed", changed)
      .Add("steps_log_marginal_likelihood", likelihood)
      .Add("steps_residual_scale", scale)
      .Add("converged", vecchia.converged)
      .Add("final_refits", vecchia.final_refits)
      .Add("flagged", vecchia.flagged)
      .Add("hyperparameter_fits", static_cast<int>(vecchia.hyperparameters.size()))
      .Add("likelihood_evaluations", evaluations)
      .Add("cv_held_out", vecchia.cv_held_out)
      .Add("cv_kernels", kernels)
      .Add("seconds", vecchia.seconds);
  return report;
}

JsonObject HyperObject(const Kernel& kernel) {
  JsonObject hyper;
  hyper.Add("g2", kernel.signal_variance());
  if (kernel.type() == KernelType::kWendland) {
    hyper.Add("radius", kernel.support_radius());
    hyper.Add("smoothness", kernel.smoothness());
  } else {
    hyper.Add("l2", kernel.length_scale2());
  }
  for (size_t i = 0; i < kernel.input_scales().size(); ++i) {
    hyper.Add("scale" + std::to_string(i + 1), kernel.input_scales()[i]);
  }
  hyper.Add("w2", kernel.noise_variance());
  return hyper;
}

}  // namespace cli
}  // namespace levgp
