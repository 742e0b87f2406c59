// levgp fit: robust fit of the leverages (and optionally the hyperparameters), saved as a model
// file.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>

#include "commands.h"
#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace cli {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// One group id per row from the values of a column, numbered in order of first appearance.
std::vector<int> GroupsFromColumn(const Table& table, int column) {
  std::map<double, int> ids;
  std::vector<int> groups(table.num_rows());
  for (int r = 0; r < table.num_rows(); ++r) {
    const auto [it, inserted] = ids.emplace(table.values(r, column), static_cast<int>(ids.size()));
    groups[r] = it->second;
  }
  return groups;
}

}  // namespace

int RunFit(const FitArgs& args) {
  const auto start = Clock::now();
  std::string error;
  if (!CheckWritable(args.model, &error)) return Fail(kExitUsage, "--model: " + error);
  if (!args.report.empty() && !CheckWritable(args.report, &error)) {
    return Fail(kExitUsage, "--report: " + error);
  }
  LoadedData data;
  if (!LoadData(args.data, &data)) return kExitUsage;

  LeveragedGP::Options options;
  options.modulation = data.modulation;
  options.likelihood.solver = data.solver;
  options.seed = args.seed;
  options.optimizer.max_iterations = args.max_iterations;
  FromString(args.gradient, &options.likelihood.gradient);  // CLI11 has checked the spelling
  options.likelihood.probes = args.probes;
  options.likelihood.seed = args.seed;
  if (!FromString(args.regularizer, &options.optimizer.regularizer)) {
    return Fail(kExitUsage, "--regularizer: unknown regularizer '" + args.regularizer +
                                "' (expected l1, l2 or none)");
  }
  // The binary flip search optimises the l1 objective only; other regularisers need PLM.
  const bool l1 = options.optimizer.regularizer == Regularizer::kL1;
  if (args.method.empty()) {
    // Tied leverages are continuous parameters of PLM; the flip search does not tie.
    if (!l1 || !args.tie_leverage_by.empty()) options.method = FitMethod::kProximal;
  } else if (!FromString(args.method, &options.method)) {
    return Fail(kExitUsage,
                "--method: unknown method '" + args.method + "' (expected binary or proximal)");
  }
  if (options.method == FitMethod::kBinary && !l1) {
    return Fail(kExitUsage,
                "--method binary needs --regularizer l1 (got " + args.regularizer + ")");
  }
  if (args.lambda >= 0.0) {
    options.optimizer.lambda = args.lambda;
    options.binary.lambda = args.lambda;
  }
  const std::string start_text =
      args.start.empty() ? (data.has_leverage ? "given" : "residual") : args.start;
  if (!FromString(start_text, &options.start)) {
    return Fail(kExitUsage,
                "--start: unknown rule '" + start_text + "' (expected residual, jitter or given)");
  }
  if (options.start == StartRule::kGiven && !data.has_leverage) {
    return Fail(kExitUsage, "--start given needs --leverage-column (the starting leverages)");
  }
  if (options.start != StartRule::kGiven && data.has_leverage) {
    Warn("--leverage-column is ignored with --start " + start_text);
  }
  if (!args.tie_leverage_by.empty()) {
    const int column = data.table.ColumnIndex(args.tie_leverage_by);
    if (column < 0) {
      Eigen::MatrixXd unused;
      SelectColumns(data.table, {args.tie_leverage_by}, &unused, &error);
      return Fail(kExitUsage, "--tie-leverage-by: " + error);
    }
    options.groups = GroupsFromColumn(data.table, column);
  }

  // Without --hyper nobody tuned the kernel: start from the data-driven guess and fit it.
  Kernel kernel = InitialKernel(data.kernel_type, data.inputs, data.outputs);
  if (args.data.ard) kernel.set_input_scales(std::vector<double>(data.inputs.cols(), 1.0));
  if (!args.data.hyper.empty()) {
    if (!ApplyHyperSpec(args.data.hyper, /*require_all=*/false, &kernel, &error)) {
      return Fail(kExitUsage, error);
    }
  }
  options.fit_hyperparameters = args.fit_hyper || args.data.hyper.empty();
  if (!kernel.IsValid(static_cast<int>(data.inputs.cols()), &error)) {
    return Fail(kExitUsage, "--hyper: " + error);
  }

  if (!args.quiet) {
    // About one line per second: the callback fires every PLM iteration.
    auto last_print = std::make_shared<Clock::time_point>(Clock::now());
    auto first = std::make_shared<bool>(true);
    options.optimizer.progress = [start, last_print, first](int iteration, double objective,
                                                            double log_marginal_likelihood,
                                                            double sparsity, double seconds) {
      const auto now = Clock::now();
      if (!*first && now - *last_print < std::chrono::seconds(1)) return;
      *first = false;
      *last_print = now;
      std::fprintf(stderr,
                   "levgp: iteration %5d  objective %.10g  log-likelihood %.10g  sparsity %.3f  "
                   "%.1f s\n",
                   iteration, objective, log_marginal_likelihood, sparsity, SecondsSince(start));
    };
    const int n = static_cast<int>(data.inputs.rows());
    options.binary.progress = [start, last_print, first, n](int stage, int round, double objective,
                                                            int flagged, double seconds) {
      const auto now = Clock::now();
      if (!*first && now - *last_print < std::chrono::seconds(1)) return;
      *first = false;
      *last_print = now;
      std::fprintf(
          stderr, "levgp: stage %d round %4d  objective %.10g  flagged %d  sparsity %.3f  %.1f s\n",
          stage, round, objective, flagged, static_cast<double>(flagged) / n, SecondsSince(start));
    };
  }
  if (!options.IsValid(&error)) return Fail(kExitUsage, "invalid options: " + error);

  LeveragedGP model(kernel, options);
  LeveragedGP::Summary summary;
  const Eigen::VectorXd initial =
      options.start == StartRule::kGiven ? data.leverage : Eigen::VectorXd();
  const bool fitted = model.Fit(data.inputs, data.outputs, &summary, initial);
  std::cerr << summary.BriefReport() << std::endl;
  if (!fitted) return Fail(kExitFailure, "fit failed: " + summary.message);

  ModelMetadata meta;
  meta.input_columns = data.input_names;
  meta.output_columns = data.output_names;
  meta.description = "levgp fit --data " + args.data.data;
  if (!SaveModel(model, meta, args.model, &error)) return Fail(kExitFailure, error);

  if (!args.report.empty()) {
    // Iterations of the leverage optimiser over all alternations: PLM iterations, or flip rounds.
    int iterations = 0;
    for (const LeverageOptimizer::Summary& s : summary.optimizer) iterations += s.iterations;
    for (const BinaryLeverageSearch::Summary& s : summary.binary) iterations += s.rounds;
    std::string termination = "not run";
    if (options.method == FitMethod::kProximal && !summary.optimizer.empty()) {
      termination = ToString(summary.optimizer.back().termination);
    } else if (options.method == FitMethod::kBinary && !summary.binary.empty()) {
      termination = summary.binary.back().success ? "converged" : summary.binary.back().message;
    }
    std::vector<int> outliers;
    for (Eigen::Index i = 0; i < model.leverage().size(); ++i) {
      if (model.leverage()[i] < 0.5) outliers.push_back(static_cast<int>(i));
    }
    JsonObject report;
    report.Add("success", summary.success)
        .Add("message", summary.message)
        .Add("n", static_cast<int>(data.inputs.rows()))
        .Add("solver", summary.solver)
        .Add("kernel", ToString(model.kernel().type()))
        .Add("modulation", ToString(options.modulation))
        .Add("method", ToString(options.method))
        .Add("regularizer", ToString(options.optimizer.regularizer))
        .Add("lambda", options.method == FitMethod::kBinary ? options.binary.lambda
                                                            : options.optimizer.lambda)
        .Add("start", ToString(summary.start))
        .Add("fit_hyper", options.fit_hyperparameters)
        .Add("leverage", model.leverage())
        .Add("iterations", iterations)
        .Add("alternations", summary.alternations)
        .Add("objective", summary.final_objective)
        .Add("log_marginal_likelihood", summary.final_log_marginal_likelihood)
        .Add("sparsity", summary.sparsity)
        .Add("termination", termination)
        .Add("hyper", HyperObject(model.kernel()))
        .Add("outliers", outliers)
        .Add("jitter", summary.jitter)
        .Add("seconds", SecondsSince(start));
    if (!WriteFileAtomically(args.report, report.Dump() + "\n", &error)) {
      return Fail(kExitFailure, error);
    }
  }
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
