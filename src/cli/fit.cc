// levgp fit: robust fit of the leverages (and optionally the hyperparameters), saved as a model
// file.
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>

#include "commands.h"
#include "levgp/io/model_io.h"
#include "levgp/io/rank_data.h"
#include "levgp/linalg/mpi_session.h"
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

// Whether the hyperparameters are fitted (no --hyper, or --fit-hyper).
bool FitsHyperparameters(const FitArgs& args) { return args.fit_hyper || args.data.hyper.empty(); }

// Whether the fit can run with the samples on the MPI ranks: MUMPS, the Wendland kernel, no
// groups, and the l1 flip search or PLM with stochastic gradients (the exact ones need K^-1 on
// rank 0). Hyperparameters are fitted on a subsample gathered from the ranks. Otherwise rank 0
// reads.
bool FitsOnRanks(const FitArgs& args, const LoadedData& data) {
  const bool l1 = args.regularizer == "l1";
  const bool binary = args.method == "binary" || (args.method.empty() && l1);
  const bool proximal = args.method == "proximal" || (args.method.empty() && !l1);
  return data.solver == SolverType::kMumps && HasMumps() &&
         data.kernel_type == KernelType::kWendland && args.tie_leverage_by.empty() &&
         ((binary && l1) || (proximal && args.gradient == "stochastic"));
}

bool FileExists(const std::string& path) {
  struct stat info {};
  return ::stat(path.c_str(), &info) == 0;
}

// The outputs' paths writable (and the plotter found): kExitSuccess, else the failure's code.
int CheckOutputs(const FitArgs& args, Plotter* plotter) {
  std::string error;
  if (!CheckWritable(args.model, &error)) return Fail(kExitUsage, "--model: " + error);
  if (!args.report.empty() && !CheckWritable(args.report, &error)) {
    return Fail(kExitUsage, "--report: " + error);
  }
  if (!args.checkpoint.empty() && !CheckWritable(args.checkpoint, &error)) {
    return Fail(kExitUsage, "--checkpoint: " + error);
  }
  if (!args.plot.empty()) {
    if (!CheckWritable(args.plot, &error)) return Fail(kExitUsage, "--plot: " + error);
    if (!FindPlotter(plotter, &error)) return Fail(kExitUsage, error);
  }
  return kExitSuccess;
}

// The model, solver, optimiser and start flags into *options, --tie-leverage-by into *groups:
// code.
int OptionsFromFlags(const FitArgs& args, const LoadedData& data, LeveragedGP::Options* out,
                     std::vector<int>* groups) {
  LeveragedGP::Options& options = *out;
  std::string error;
  options.model.modulation = data.modulation;
  FromString(args.mean, &options.model.mean);  // CLI11 has checked the spelling
  FromString(args.output_scale, &options.model.output_scale);
  options.likelihood.solver = data.solver;
  ApplySolverFlags(args.data, &options.likelihood);
  options.seed = args.seed;
  options.search.proximal.max_iterations = args.max_iterations;
  FromString(args.gradient, &options.likelihood.gradient);  // CLI11 has checked the spelling
  options.likelihood.probes = args.probes;
  options.likelihood.seed = args.seed;
  if (!ParseMemoryLimit(args.data.max_memory, &options.likelihood.max_memory_bytes, &error))
    return Fail(kExitUsage, error);
  if (!FromString(args.regularizer, &options.search.penalty.regularizer)) {
    return Fail(kExitUsage, "--regularizer: unknown regularizer '" + args.regularizer +
                                "' (expected l1, l2 or none)");
  }
  // The binary flip search optimises the l1 objective only; other regularisers need PLM.
  const bool l1 = options.search.penalty.regularizer == Regularizer::kL1;
  if (args.method.empty()) {
    // The flip search ties leverages by flipping whole groups (exact group gains); PLM keeps the
    // other regularisers.
    if (!l1) options.search.method = FitMethod::kProximal;
  } else if (!FromString(args.method, &options.search.method)) {
    return Fail(kExitUsage, "--method: unknown method '" + args.method +
                                "' (expected binary, proximal or none)");
  }
  if (options.search.method == FitMethod::kBinary && !l1) {
    return Fail(kExitUsage,
                "--method binary needs --regularizer l1 (got " + args.regularizer + ")");
  }
  if (args.lambda >= 0.0) {
    options.search.penalty.lambda = args.lambda;
  }
  const std::string start_text =
      args.start.empty() ? (data.has_leverage ? "given" : "residual") : args.start;
  if (!FromString(start_text, &options.search.start)) {
    return Fail(kExitUsage,
                "--start: unknown rule '" + start_text + "' (expected residual, jitter or given)");
  }
  if (options.search.start == StartRule::kGiven && !data.has_leverage) {
    return Fail(kExitUsage, "--start given needs --leverage-column (the starting leverages)");
  }
  if (options.search.start != StartRule::kGiven && data.has_leverage) {
    Warn("--leverage-column is ignored with --start " + start_text);
  }
  if (!args.tie_leverage_by.empty()) {
    const int column = data.table.ColumnIndex(args.tie_leverage_by);
    if (column < 0) {
      Eigen::MatrixXd unused;
      SelectColumns(data.table, {args.tie_leverage_by}, &unused, &error);
      return Fail(kExitUsage, "--tie-leverage-by: " + error);
    }
    *groups = GroupsFromColumn(data.table, column);
  }
  return kExitSuccess;
}

// Resume: from --resume, or from an existing --checkpoint. The checkpoint must belong to this
// data (fingerprint) and kernel type; its kernel and leverages replace the start (*kernel,
// *leverage, the options' start). kExitSuccess, else the failure's code.
int ResumeFromCheckpoint(const FitArgs& args, const LoadedData& data, int n, int dims,
                         std::uint64_t fingerprint, Kernel* kernel, Eigen::VectorXd* leverage,
                         LeveragedGP::Options* options) {
  const std::string resume_path =
      !args.resume.empty()
          ? args.resume
          : (!args.checkpoint.empty() && FileExists(args.checkpoint) ? args.checkpoint : "");
  if (resume_path.empty()) return kExitSuccess;
  std::string error;
  Checkpoint checkpoint;
  if (!LoadCheckpoint(resume_path, &checkpoint, &error)) return Fail(kExitUsage, error);
  if (checkpoint.leverage.size() != n || checkpoint.data_fingerprint != fingerprint) {
    return Fail(kExitUsage, resume_path + ": the checkpoint belongs to other data (" +
                                std::to_string(checkpoint.leverage.size()) +
                                " samples, different values); delete it or choose another file");
  }
  // With --kernel auto the robust start may have moved from SE to a Matern kernel.
  const bool chosen = data.choose_kernel && !checkpoint.kernel.IsCompact();
  if ((checkpoint.kernel.type() != kernel->type() && !chosen) ||
      checkpoint.kernel.input_scales().size() != kernel->input_scales().size()) {
    return Fail(kExitUsage, resume_path + ": the checkpoint's kernel (" + checkpoint.kernel.Name() +
                                ") does not match --kernel/--ard");
  }
  if (!checkpoint.kernel.IsValid(dims, &error)) return Fail(kExitUsage, resume_path + ": " + error);
  if (!args.data.hyper.empty()) Warn("--hyper is ignored: resuming from " + resume_path);
  *kernel = checkpoint.kernel;
  *leverage = checkpoint.leverage.cwiseMax(0.0).cwiseMin(1.0);
  options->search.start = StartRule::kGiven;
  options->resume.initial_hyperparameter_fit = false;
  options->resume.search_stage = checkpoint.search_stage;
  if (!args.quiet) {
    std::fprintf(stderr, "levgp: resuming from %s (%d of %d samples flagged)\n",
                 resume_path.c_str(), static_cast<int>((leverage->array() < 0.5).count()),
                 static_cast<int>(leverage->size()));
  }
  return kExitSuccess;
}

// Checkpoints: the latest state is kept on every iteration, written every checkpoint_interval
// seconds, and once more if the fit is interrupted (FitDisplay keeps it up to date).
struct CheckpointState {
  Checkpoint latest;
  bool has_state = false;
  bool write_failed = false;
  Clock::time_point last_write = Clock::now();
  std::string path;

  bool Write() {
    std::string write_error;
    if (!SaveCheckpoint(latest, path, &write_error)) {
      if (!write_failed) Warn("checkpoint not written: " + write_error);
      write_failed = true;
      return false;
    }
    last_write = Clock::now();
    return true;
  }
};

// The fit's callback: progress lines on stderr, about one a second (PLM and the flip search
// report every iteration), and the latest state for --checkpoint, written every `interval`
// seconds.
class FitDisplay : public FitCallback {
 public:
  FitDisplay(Clock::time_point start, bool quiet, CheckpointState* checkpoint, double interval)
      : start_(start), quiet_(quiet), checkpoint_(checkpoint), interval_(interval) {}

  void OnProgress(const FitProgress& p) override {
    if (quiet_) return;
    if (p.stage == FitProgress::Stage::kRobustStart) {
      std::fprintf(stderr, "levgp: robust step %d  trims %d  %.1f s\n", p.step, p.samples_out,
                   SecondsSince(start_));
      return;
    }
    const auto now = Clock::now();
    if (!first_ && now - last_print_ < std::chrono::seconds(1)) return;
    first_ = false;
    last_print_ = now;
    if (p.stage == FitProgress::Stage::kProximal) {
      std::fprintf(stderr,
                   "levgp: iteration %5d  objective %.10g  log-likelihood %.10g  sparsity %.3f  "
                   "%.1f s\n",
                   p.step, p.objective, p.log_marginal_likelihood, p.sparsity,
                   SecondsSince(start_));
    } else {
      std::fprintf(
          stderr, "levgp: stage %d round %4d  objective %.10g  flagged %d  sparsity %.3f  %.1f s\n",
          p.noise_stage, p.step, p.objective, p.samples_out, p.sparsity, SecondsSince(start_));
    }
  }

  void OnCheckpoint(const Eigen::VectorXd& leverage, const Kernel& kernel,
                    int search_stage) override {
    if (checkpoint_ == nullptr) return;
    checkpoint_->latest.leverage = leverage;
    checkpoint_->latest.kernel = kernel;
    checkpoint_->latest.search_stage = search_stage;
    ++checkpoint_->latest.stage;
    checkpoint_->has_state = true;
    if (SecondsSince(checkpoint_->last_write) >= interval_) checkpoint_->Write();
  }

 private:
  Clock::time_point start_;
  bool quiet_;
  CheckpointState* checkpoint_;  // null without --checkpoint
  double interval_;
  Clock::time_point last_print_ = Clock::now();
  bool first_ = true;
};

// The --report document of a finished fit.
JsonObject FitReport(const LeveragedGP& model, const LeveragedGP::Options& options,
                     const LeveragedGP::Summary& summary, int n, bool on_ranks,
                     Clock::time_point start) {
  // Iterations of the leverage optimiser over all alternations: PLM iterations, or flip rounds.
  int iterations = 0;
  for (const LeverageOptimizer::Summary& s : summary.optimizer) iterations += s.iterations;
  for (const BinaryLeverageSearch::Summary& s : summary.binary) iterations += s.rounds;
  std::string termination = "not run";
  if (options.search.method == FitMethod::kNone) {
    termination = "plain GP";
  } else if (options.search.method == FitMethod::kProximal && !summary.optimizer.empty()) {
    termination = ToString(summary.optimizer.back().termination);
  } else if (options.search.method == FitMethod::kBinary && !summary.binary.empty()) {
    termination = summary.binary.back().success ? "converged" : summary.binary.back().message;
  }
  std::vector<int> outliers;
  for (Eigen::Index i = 0; i < model.leverage().size(); ++i) {
    if (model.leverage()[i] < 0.5) outliers.push_back(static_cast<int>(i));
  }
  JsonObject report;
  report.Add("success", summary.success)
      .Add("message", summary.message)
      .Add("n", n)
      .Add("solver", summary.solver)
      .Add("data_on_ranks", on_ranks)
      .Add("kernel", model.kernel().Name())
      .Add("modulation", ToString(options.model.modulation))
      .Add("mean", ToString(options.model.mean))
      .Add("output_scale", ToString(options.model.output_scale))
      .Add("output_scales", Eigen::VectorXd(model.output_scale().transpose()))
      .Add("final_refits", summary.robust.final_refits + summary.vecchia.final_refits)
      .Add("method", ToString(options.search.method))
      .Add("regularizer", ToString(options.search.penalty.regularizer))
      .Add("lambda", options.search.method == FitMethod::kBinary ? options.search.penalty.lambda
                                                                 : options.search.penalty.lambda)
      .Add("start", ToString(summary.start))
      .Add("fit_hyper", options.hyperparameters.fit)
      .Add("leverage", model.leverage())
      .Add("robust_scores", summary.robust.scores)
      .Add("iterations", iterations)
      .Add("alternations", summary.alternations)
      .Add("objective", summary.final_objective)
      .Add("log_marginal_likelihood", summary.final_log_marginal_likelihood)
      .Add("sparsity", summary.sparsity)
      .Add("termination", termination)
      .Add("hyper", HyperObject(model.kernel()))
      .Add("kernel_likelihoods", KernelLikelihoods(summary.robust))
      .Add("outliers", outliers)
      .Add("jitter", summary.jitter)
      .Add("seconds", SecondsSince(start));
  // What ran, not what was asked: auto is the nearest-neighbour model above 5,000 samples too.
  // The robust start's steps on every sample (CHOLMOD, MUMPS) report the same record.
  if (summary.solver == ToString(SolverType::kVecchia))
    report.Add("vecchia", VecchiaReport(summary.vecchia));
  else if (summary.robust.on_every_sample)
    report.Add("vecchia", VecchiaReport(summary.robust.vecchia));
  return report;
}

}  // namespace

int RunFit(const FitArgs& args) {
  const auto start = Clock::now();
  std::string error;
  Plotter plotter;
  if (const int code = CheckOutputs(args, &plotter); code != kExitSuccess) return code;
  // From before the data loads (seconds for 10^6 rows), so that a signal then is honoured as one
  // later is, not by the default action. It stays until the outputs are written: a signal during
  // the writes is honoured after them, by removing what was written (WriteFileAtomically leaves no
  // temporary file).
  const InterruptScope interrupt_scope;
  const std::string kInterrupted = "interrupted: no model or report written";
  LoadedData data;
  if (!ParseDataFlags(args.data, &data)) return kExitUsage;
  // With MUMPS and a fit that reads only statistics and subsamples of the data (FitsOnRanks),
  // each rank reads its part of the file and no process holds the data.
  bool on_ranks = FitsOnRanks(args, data);
  RankSamples samples;
  // Up to max_ball_samples the flip search ends with ball sweeps, which read B in this process;
  // the robust start needs more samples than its subsample.
  const long long min_samples =
      1LL + std::max(BinaryLeverageSearch::Options().max_ball_samples,
                     FitsHyperparameters(args) ? HyperparameterOptions().subsample : 0);
  if (!LoadDataOnRanksOrHere(args.data, min_samples, &on_ranks, &data, &samples)) return kExitUsage;
  if (Interrupted()) return Fail(kExitInterrupted, kInterrupted);
  const int n = on_ranks ? static_cast<int>(samples.n) : static_cast<int>(data.inputs.rows());
  const int dims = on_ranks ? samples.dims : static_cast<int>(data.inputs.cols());

  LeveragedGP::Options options;
  std::vector<int> groups;
  if (const int code = OptionsFromFlags(args, data, &options, &groups); code != kExitSuccess)
    return code;

  // Without --hyper nobody tuned the kernel: start from the data-driven guess and fit it.
  Kernel kernel =
      on_ranks ? InitialKernel(data.kernel_type, samples, data.kernel_smoothness)
               : InitialKernel(data.kernel_type, data.inputs, data.outputs, data.kernel_smoothness);
  if (args.data.ard) kernel.set_input_scales(std::vector<double>(dims, 1.0));
  if (!args.data.hyper.empty()) {
    if (!ApplyHyperSpec(args.data.hyper, /*require_all=*/false, &kernel, &error)) {
      return Fail(kExitUsage, error);
    }
  }
  options.hyperparameters.fit = FitsHyperparameters(args);
  options.hyperparameters.robust_start = args.hyper_start == "robust";
  if (data.choose_kernel && options.hyperparameters.fit) {
    // Only the type and smoothness of a candidate count: the robust start fits it from its own
    // kernel's hyperparameters.
    for (int smoothness = 0; smoothness < 3; ++smoothness)
      options.robust_start.kernel_candidates.push_back(Kernel::Matern(1.0, 1.0, 1.0, smoothness));
  }
  if (!kernel.IsValid(dims, &error)) return Fail(kExitUsage, "--hyper: " + error);

  const std::uint64_t fingerprint =
      on_ranks ? DataFingerprint(samples) : DataFingerprint(data.inputs, data.outputs);
  Eigen::VectorXd resumed_leverage;
  if (const int code = ResumeFromCheckpoint(args, data, n, dims, fingerprint, &kernel,
                                            &resumed_leverage, &options);
      code != kExitSuccess)
    return code;

  CheckpointState checkpoint_state;
  checkpoint_state.latest.data_fingerprint = fingerprint;
  checkpoint_state.latest.kernel = kernel;
  checkpoint_state.path = args.checkpoint;
  FitDisplay display(start, args.quiet, args.checkpoint.empty() ? nullptr : &checkpoint_state,
                     args.checkpoint_interval);
  options.callback = &display;
  options.should_stop = &Interrupted;
  if (!options.IsValid(&error)) return Fail(kExitUsage, "invalid options: " + error);

  LeveragedGP model(kernel, options);
  LeveragedGP::Summary summary;
  const Eigen::VectorXd initial =
      resumed_leverage.size() > 0
          ? resumed_leverage
          : (options.search.start == StartRule::kGiven ? data.leverage : Eigen::VectorXd());
  // FitsOnRanks keeps --tie-leverage-by in this process, so a fit on the ranks has no groups.
  const bool fitted = on_ranks ? model.Fit(samples, &summary, initial)
                               : model.Fit(data.inputs, data.outputs, &summary, initial, groups);
  if (!args.quiet && (summary.robust.steps > 0 || summary.robust.success)) {
    std::cerr << "levgp: " << summary.robust.BriefReport() << std::endl;
    for (const HyperparameterFit::Summary& fit : summary.robust.fits)
      std::cerr << "levgp:   " << fit.BriefReport() << std::endl;
  }
  std::cerr << summary.BriefReport() << std::endl;
  if ((!fitted && summary.cancelled) || Interrupted()) {
    std::string saved;
    if (!args.checkpoint.empty() && checkpoint_state.has_state && checkpoint_state.Write())
      saved = "; the latest state is in " + args.checkpoint + " (rerun to resume)";
    return Fail(kExitInterrupted, kInterrupted + saved);
  }
  if (!fitted) return Fail(kExitFailure, "fit failed: " + summary.message);
  if (summary.jitter > 0.0) {
    Warn(
        "K was not numerically positive definite: the final factorisation added a diagonal "
        "jitter of " +
        FormatDouble(summary.jitter) + " (reported as \"jitter\")");
  }

  ModelMetadata meta;
  meta.input_columns = data.input_names;
  meta.output_columns = data.output_names;
  meta.description = "levgp fit --data " + args.data.data;
  // A signal while the outputs are written: remove those written so far (each was written whole
  // or not at all), so that an interrupted fit leaves no model or report.
  std::vector<std::string> written;
  auto interrupted_while_writing = [&written] {
    if (!Interrupted()) return false;
    for (const std::string& path : written) std::remove(path.c_str());
    return true;
  };
  if (!(on_ranks ? SaveModelFromRanks(model, meta, args.model, &error)
                 : SaveModel(model, meta, args.model, &error)))
    return Fail(kExitFailure, error);
  written.push_back(args.model);
  if (interrupted_while_writing()) return Fail(kExitInterrupted, kInterrupted);
  if (!args.checkpoint.empty()) {
    // The fit is complete: the checkpoint now records the final state.
    checkpoint_state.latest.leverage = model.leverage();
    checkpoint_state.latest.kernel = model.kernel();
    checkpoint_state.Write();
  }

  if (!args.report.empty()) {
    const JsonObject report = FitReport(model, options, summary, n, on_ranks, start);
    if (!WriteFileAtomically(args.report, report.Dump() + "\n", &error)) {
      return Fail(kExitFailure, error);
    }
    written.push_back(args.report);
    if (interrupted_while_writing()) return Fail(kExitInterrupted, kInterrupted);
  }
  if (!args.plot.empty()) {
    // The model file holds the training data and leverages; the data file only adds the groups.
    std::vector<std::string> plot_args = {args.model, args.plot};
    if (!args.tie_leverage_by.empty()) {
      plot_args.insert(plot_args.end(),
                       {"--data", args.data.data, "--groups", args.tie_leverage_by});
    }
    if (!RunPlotter(plotter, plot_args, &error)) return Fail(kExitFailure, error);
  }
  if (interrupted_while_writing()) return Fail(kExitInterrupted, kInterrupted);
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
