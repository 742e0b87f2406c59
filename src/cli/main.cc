// levgp: the command-line front end of the library (evaluate, fit, predict, demo, experiment).
//
// Exit codes: 0 success; 2 bad usage or bad input (flags, CSV, --hyper, invalid options); 1
// numerical failure or an output that could not be written. Errors go to stderr as "levgp: error:
// ...".
#include <CLI/CLI.hpp>
#include <csignal>
#include <exception>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "commands.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/version.h"

namespace {

using levgp::cli::DataArgs;

void AddDataFlags(CLI::App* command, DataArgs* data, bool hyper_required) {
  command->add_option("--data", data->data, "CSV file with a header row")->required();
  command->add_option("--inputs", data->inputs, "Input columns, comma separated (x1,x2)")
      ->required();
  command->add_option("--outputs", data->outputs, "Output columns, comma separated (y or y1,y2)")
      ->required();
  command
      ->add_option("--kernel", data->kernel,
                   "Base kernel: auto (wendland when --hyper has radius= or --solver is "
                   "cholmod, else the likeliest of se and the materns on the robust start's "
                   "inliers) | se | matern12 | matern32 | matern52 | wendland")
      ->check(CLI::IsMember({"auto", "se", "matern12", "matern32", "matern52", "wendland"}))
      ->capture_default_str();
  auto* hyper = command->add_option(
      "--hyper", data->hyper,
      "Hyperparameters: g2=..,l2=..,w2=.. (se, matern) or g2=..,radius=..,w2=..[,smoothness=k] "
      "(wendland)");
  if (hyper_required) hyper->required();
  command->add_option("--leverage-column", data->leverage_column,
                      "Column of leverages in [-1, 1] (default: all ones)");
  command->add_option("--modulation", data->modulation, "Leverage modulation: smooth | linear")
      ->check(CLI::IsMember({"smooth", "linear"}))
      ->capture_default_str();
  command->add_flag("--ard", data->ard,
                    "One scale per input dimension (ARD): --hyper keys scale1..scaleD, all 1 "
                    "by default, fitted with the other hyperparameters");
  command
      ->add_option("--solver", data->solver,
                   "Factorisation: auto (se, matern: dense up to 5000 samples, beyond it vecchia, "
                   "or full-scale with --tie-leverage-by; wendland: dense or cholmod) | dense | "
                   "cholmod | full-scale | mumps (MPI "
                   "builds: mpirun -np R levgp fit --solver mumps ...; wendland on MUMPS, or "
                   "the full-scale model with its sparse part on MUMPS; docs/scale_out.md) | "
                   "vecchia (nearest-neighbour likelihood and kriging, every sample; "
                   "docs/sparse_accuracy.md)")
      ->check(CLI::IsMember({"dense", "cholmod", "full-scale", "auto", "mumps", "vecchia"}))
      ->capture_default_str();
  command
      ->add_option("--mumps-min-samples", data->mumps_min_samples,
                   "--solver mumps on fewer samples factorises with CHOLMOD on rank 0 (MUMPS's "
                   "per-step latency outweighs small problems); 0: always MUMPS")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  command
      ->add_option("--probe-distance", data->probe_distance,
                   "--solver mumps above 20000 samples: diag(K^-1) by probing; samples closer "
                   "than this many support radii never share a probe (larger: more accurate, "
                   "more probe solves)")
      ->check(CLI::Range(0.5, 100.0))
      ->capture_default_str();
  command->add_flag("--parallel-analysis", data->parallel_analysis,
                    "--solver mumps: order K's graph with PT-Scotch on every rank instead of on "
                    "rank 0 alone (for graphs too large for one rank; its ordering costs more "
                    "flops per factorisation)");
  command
      ->add_option("--inducing", data->inducing,
                   "Full-scale approximation: inducing points of its low-rank part")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  command
      ->add_option("--taper-neighbours", data->taper_neighbours,
                   "Full-scale approximation: mean neighbours inside its taper")
      ->check(CLI::Range(1.0, 100000.0))
      ->capture_default_str();
  command
      ->add_option("--neighbours", data->neighbours,
                   "--solver vecchia: earlier samples each sample is conditioned on in the "
                   "likelihood")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  command
      ->add_option("--prediction-neighbours", data->prediction_neighbours,
                   "--solver vecchia: training samples each prediction is kriged from")
      ->check(CLI::Range(1, 5000))
      ->capture_default_str();
  command->add_option("--max-memory", data->max_memory,
                      "Refuse problems whose estimated memory exceeds this (e.g. 2G, 512M, "
                      "unlimited; default 75% of physical memory)");
}

// levgp evaluate and its flags.
CLI::App* AddEvaluateCommand(CLI::App* app, levgp::cli::EvaluateArgs* evaluate) {
  CLI::App* evaluate_command = app->add_subcommand(
      "evaluate",
      "Log marginal likelihood and its gradients at given leverages and hyperparameters");
  AddDataFlags(evaluate_command, &evaluate->data, /*hyper_required=*/true);
  evaluate_command->add_option("--gradient", evaluate->gradient, "Trace terms: exact | stochastic")
      ->check(CLI::IsMember({"exact", "stochastic"}))
      ->capture_default_str();
  evaluate_command->add_option("--probes", evaluate->probes, "Probe vectors (stochastic)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  evaluate_command->add_option("--seed", evaluate->seed, "Seed of the probes")
      ->capture_default_str();
  evaluate_command->add_option("--report", evaluate->report, "Report JSON file")->required();
  return evaluate_command;
}

// --help lists the flags by concern, in the groups of LeveragedGP::Options (docs/options.md).
void GroupFlags(CLI::App* command) {
  const std::vector<std::pair<const char*, std::vector<const char*>>> groups = {
      {"Data", {"--data", "--inputs", "--outputs", "--leverage-column", "--tie-leverage-by"}},
      {"Model", {"--kernel", "--hyper", "--ard", "--modulation", "--mean", "--output-scale"}},
      {"Likelihood (solver)",
       {"--solver", "--gradient", "--probes", "--max-memory", "--inducing", "--taper-neighbours",
        "--neighbours", "--prediction-neighbours", "--mumps-min-samples", "--probe-distance",
        "--parallel-analysis"}},
      {"Leverage search", {"--method", "--regularizer", "--lambda", "--start", "--max-iterations"}},
      {"Hyperparameters", {"--fit-hyper", "--hyper-start"}},
      {"Shared", {"--seed"}},
      {"Output", {"--model", "--report", "--plot", "--quiet"}},
      {"Checkpoints", {"--checkpoint", "--checkpoint-interval", "--resume"}},
  };
  for (const auto& [group, flags] : groups) {
    for (const char* flag : flags) {
      if (CLI::Option* option = command->get_option_no_throw(flag)) option->group(group);
    }
  }
}

// levgp fit and its flags.
CLI::App* AddFitCommand(CLI::App* app, levgp::cli::FitArgs* fit) {
  CLI::App* fit_command = app->add_subcommand(
      "fit", "Robust fit of the leverages (and hyperparameters); saves a model");
  AddDataFlags(fit_command, &fit->data, /*hyper_required=*/false);
  fit_command->add_option("--regularizer", fit->regularizer, "l1 | l2 | none")
      ->check(CLI::IsMember({"l1", "l2", "none"}))
      ->capture_default_str();
  fit_command
      ->add_option("--method", fit->method,
                   "Leverage optimiser: binary (flip search, l1 only) | proximal (PLM) | none "
                   "(the plain GP: leverages fixed at 1, the same hyperparameter fit, maximum "
                   "likelihood on all samples); default binary for l1, proximal otherwise")
      ->check(CLI::IsMember({"binary", "proximal", "none"}));
  fit_command
      ->add_option("--lambda", fit->lambda,
                   "Weight of the regulariser, one for every method (default 2: kDefaultLambda)")
      ->check(CLI::NonNegativeNumber);
  fit_command->add_flag("--fit-hyper", fit->fit_hyper,
                        "Fit the hyperparameters too (always on without --hyper)");
  fit_command
      ->add_option("--hyper-start", fit->hyper_start,
                   "Fitted hyperparameters: robust (trimmed maximum likelihood, outliers cannot "
                   "move them) | plain (maximum likelihood on all samples, then refits)")
      ->check(CLI::IsMember({"robust", "plain"}))
      ->capture_default_str();
  fit_command
      ->add_option("--start", fit->start,
                   "Start rule: residual | jitter | given (default: given with "
                   "--leverage-column, else residual)")
      ->check(CLI::IsMember({"residual", "jitter", "given"}));
  fit_command->add_option("--seed", fit->seed, "Seed of the start jitter")->capture_default_str();
  fit_command->add_option("--max-iterations", fit->max_iterations, "PLM iterations per alternation")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  fit_command
      ->add_option("--gradient", fit->gradient,
                   "Trace terms of the PLM gradient: exact | stochastic (Rademacher probes)")
      ->check(CLI::IsMember({"exact", "stochastic"}))
      ->capture_default_str();
  fit_command->add_option("--probes", fit->probes, "Probe vectors per gradient (stochastic)")
      ->check(CLI::Range(2, 1 << 20))
      ->capture_default_str();
  fit_command->add_option("--tie-leverage-by", fit->tie_leverage_by,
                          "Column whose equal values share one leverage (e.g. demonstration id)");
  fit_command
      ->add_option("--mean", fit->mean,
                   "Prior mean: constant (each output's median) | linear (a plane in the "
                   "inputs by least absolute deviations; the GP models what it leaves)")
      ->check(CLI::IsMember({"constant", "linear"}))
      ->capture_default_str();
  fit_command
      ->add_option("--output-scale", fit->output_scale,
                   "Several outputs: robust (each its own scale, 1.4826 MAD) | standard "
                   "(mean and standard deviation, scikit-learn's normalize_y) | shared")
      ->check(CLI::IsMember({"robust", "standard", "shared"}))
      ->capture_default_str();
  fit_command->add_option("--model", fit->model, "Model JSON file to write")->required();
  fit_command->add_option("--report", fit->report, "Report JSON file");
  fit_command->add_option("--plot", fit->plot,
                          "Also draw the fit as a PNG (needs python3 with numpy and matplotlib: "
                          "runs the installed levgp plot script)");
  fit_command->add_flag("--quiet", fit->quiet, "No progress lines on stderr");
  fit_command->add_option("--checkpoint", fit->checkpoint,
                          "Write the leverages and hyperparameters to this file periodically "
                          "(atomically); an existing checkpoint is resumed from");
  fit_command
      ->add_option("--checkpoint-interval", fit->checkpoint_interval,
                   "Seconds between checkpoint writes")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  fit_command->add_option("--resume", fit->resume,
                          "Resume from this checkpoint (same data; leverages and kernel)");
  GroupFlags(fit_command);
  return fit_command;
}

// levgp predict and its flags.
CLI::App* AddPredictCommand(CLI::App* app, levgp::cli::PredictArgs* predict) {
  CLI::App* predict_command =
      app->add_subcommand("predict", "Predictive mean and variances of a saved model");
  predict_command->add_option("--model", predict->model, "Model JSON file (from levgp fit)")
      ->required();
  predict_command->add_option("--data", predict->data, "CSV with the model's input columns")
      ->required();
  predict_command
      ->add_option("--out", predict->out,
                   "CSV to write: NAME_mean, NAME_var, NAME_noisy_var per output")
      ->required();
  predict_command->add_flag("--mean-only", predict->mean_only,
                            "Write NAME_mean only (skips the variances' solve per test point)");
  return predict_command;
}

// levgp demo and its flags.
CLI::App* AddDemoCommand(CLI::App* app, levgp::cli::DemoArgs* demo) {
  CLI::App* demo_command = app->add_subcommand(
      "demo", "Self-contained demonstration (negative example; robust 2-D field)");
  demo_command->add_option("--seed", demo->seed, "Seed of the synthetic field")
      ->capture_default_str();
  demo_command->add_option("--sensors", demo->sensors, "Sensors in the 2-D field")
      ->check(CLI::Range(20, 5000))
      ->capture_default_str();
  demo_command->add_option("--outlier-share", demo->outlier_share, "Share of outlying sensors")
      ->check(CLI::Range(0.0, 0.5))
      ->capture_default_str();
  return demo_command;
}

// levgp experiment and its flags.
CLI::App* AddExperimentCommand(CLI::App* app, levgp::cli::ExperimentArgs* experiment) {
  CLI::App* experiment_command = app->add_subcommand(
      "experiment", "The paper's experiments: sensory fields (Fig. 4-5) or navigation (Fig. 6-7)");
  experiment_command->add_option("kind", experiment->kind, "field | navigation | robustness")
      ->check(CLI::IsMember({"field", "navigation", "robustness"}));
  experiment_command->add_option("--runs", experiment->runs, "Runs per outlier rate")
      ->check(CLI::PositiveNumber);
  experiment_command
      ->add_option("--n,--trajectories", experiment->n,
                   "Sensors (field) or trajectories (navigation; --trajectories is the same)")
      ->check(CLI::PositiveNumber);
  experiment_command->add_option("--outlier-rates", experiment->outlier_rates,
                                 "Comma-separated rates in [0, 1), e.g. 0,0.1,0.2");
  experiment_command->add_option("--methods", experiment->methods,
                                 "Comma-separated method names (default: all)");
  experiment_command->add_option("--out", experiment->out, "Directory for the CSV results");
  experiment_command
      ->add_option("--threads", experiment->threads, "Threads over runs (0: all cores)")
      ->check(CLI::NonNegativeNumber);
  experiment_command->add_option("--seed", experiment->seed, "Experiment seed")
      ->capture_default_str();
  experiment_command->add_option("--real", experiment->real, "Real field: walker | jura | meuse")
      ->check(CLI::IsMember({"walker", "jura", "meuse"}));
  experiment_command
      ->add_option("--kernel", experiment->kernel, "Field kernel: auto | se | wendland")
      ->check(CLI::IsMember({"auto", "se", "wendland"}))
      ->capture_default_str();
  experiment_command->add_flag("--fixed-hyper", experiment->fixed_hyper,
                               "Field: hold every method's kernel at the data-driven start "
                               "(InitialKernel) instead of fitting it per run (for large --n)");
  experiment_command->add_option(
      "--outlier-kinds", experiment->outlier_kinds,
      "Navigation: kinds of bad demonstrations, comma-separated, taken in "
      "turn: other-map (default), novice, adversary");
  experiment_command->add_flag("--isotropic", experiment->isotropic,
                               "Navigation: one length scale for all policy features instead of "
                               "ARD (the set-up of the first navigation tables)");
  experiment_command
      ->add_option("--taper-neighbours", experiment->taper_neighbours,
                   "Navigation: mean neighbours in the full-scale model's taper above "
                   "5,000 samples (default 400; the library's 50 suits 2-D fields)")
      ->check(CLI::NonNegativeNumber);
  experiment_command
      ->add_option("--solver", experiment->solver,
                   "Navigation: the leverage methods' solver: auto (full-scale above "
                   "5,000 samples for the tied methods) | dense | full-scale | vecchia")
      ->check(CLI::IsMember({"auto", "dense", "full-scale", "vecchia"}))
      ->capture_default_str();
  experiment_command
      ->add_option("--datasets-dir", experiment->datasets_dir, "Directory of the real data sets")
      ->capture_default_str();
  experiment_command->add_option("--export-example", experiment->export_example,
                                 "Write the bundled example field CSV to this file and exit");
  experiment_command->add_flag("--quiet", experiment->quiet, "No progress lines on stderr");
  experiment_command->add_option("--datasets", experiment->datasets,
                                 "Robustness: synthetic,meuse,jura,walker,pm10 (default: all)");
  experiment_command->add_option("--types", experiment->types,
                                 "Robustness: none,field,spikes,shift,blobs (default: all)");
  experiment_command->add_option("--rates", experiment->rates,
                                 "Robustness: comma-separated rates in [0, 0.5) "
                                 "(default: 0,0.01,0.05,0.1,0.2,0.3)");
  return experiment_command;
}

// Parses the command line into the subcommands' arguments: -1 to go on, else the exit code
// (--help, or a usage error reported on stderr).
int Parse(CLI::App* app, int argc, char** argv) {
  try {
    app->parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) return app->exit(e);
    // CLI11 checks required flags before unknown ones; a misspelt flag is the likelier mistake, so
    // name it first.
    std::string message = e.what();
    const std::vector<std::string> extras = app->remaining(/*recurse=*/true);
    if (!extras.empty() && dynamic_cast<const CLI::ExtrasError*>(&e) == nullptr) {
      message = "unknown argument";
      message += extras.size() > 1 ? "s:" : ":";
      for (const std::string& extra : extras) message += " " + extra;
      message += std::string(" (and: ") + e.what() + ")";
    }
    std::cerr << "levgp: error: " << message << "\n"
              << "Run 'levgp --help' or 'levgp <command> --help' for usage." << std::endl;
    return levgp::cli::kExitUsage;
  }
  return -1;
}

int Run(int argc, char** argv) {
  CLI::App app{"levgp: leveraged Gaussian processes, robust learning from demonstration"};
  app.require_subcommand(1);
  // The same version as the library's and the Python package's (project(levgp VERSION ...)).
  app.set_version_flag("--version", std::string(levgp::Version()));
  levgp::cli::EvaluateArgs evaluate;
  levgp::cli::FitArgs fit;
  levgp::cli::PredictArgs predict;
  levgp::cli::DemoArgs demo;
  levgp::cli::ExperimentArgs experiment;
  CLI::App* evaluate_command = AddEvaluateCommand(&app, &evaluate);
  CLI::App* fit_command = AddFitCommand(&app, &fit);
  CLI::App* predict_command = AddPredictCommand(&app, &predict);
  CLI::App* demo_command = AddDemoCommand(&app, &demo);
  CLI::App* experiment_command = AddExperimentCommand(&app, &experiment);
  if (const int code = Parse(&app, argc, argv); code >= 0) return code;

  if (evaluate_command->parsed()) return levgp::cli::RunEvaluate(evaluate);
  if (fit_command->parsed()) return levgp::cli::RunFit(fit);
  if (predict_command->parsed()) return levgp::cli::RunPredict(predict);
  if (demo_command->parsed()) return levgp::cli::RunDemo(demo);
  if (experiment_command->parsed()) return levgp::cli::RunExperiment(experiment);
  return levgp::cli::Fail(levgp::cli::kExitUsage, "no command given");
}

}  // namespace

int main(int argc, char** argv) {
  // The library reports failures as bool + message; this is the last firewall for anything else
  // (std::bad_alloc), so that the tool never ends without saying why.
  try {
    // Under mpirun only rank 0 runs the command (and so alone reads flags, prints and writes);
    // the other ranks serve its MUMPS steps until it ends (docs/scale_out.md).
    levgp::MpiSession mpi(&argc, &argv);
    if (!mpi.is_root()) {
      // mpirun forwards SIGINT and SIGTERM to every rank. Rank 0 stops at its next poll, leaves
      // nothing behind and ends the session; a worker that died of the signal at once would
      // leave rank 0 inside a collective MUMPS step with a missing peer.
      std::signal(SIGINT, SIG_IGN);
      std::signal(SIGTERM, SIG_IGN);
      return mpi.ServeWorkers() ? 0 : levgp::cli::kExitFailure;
    }
    return Run(argc, argv);
  } catch (const std::exception& e) {
    return levgp::cli::Fail(levgp::cli::kExitFailure,
                            std::string("unexpected failure: ") + e.what());
  }
}
