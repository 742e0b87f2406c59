// Private to the levgp command-line tool: the subcommands and the helpers they share. The tool is a
// thin consumer of the public API (include/levgp/), nothing here is part of the library.
#ifndef LEVGP_CLI_COMMANDS_H_
#define LEVGP_CLI_COMMANDS_H_

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "levgp/io/rank_data.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/robust_start.h"
#include "levgp/optim/vecchia_fit.h"

namespace levgp {
namespace cli {

/// Exit codes of the tool.
inline constexpr int kExitSuccess = 0;
/// A numerical failure (factorisation, non-finite result) or an output that could not be written.
inline constexpr int kExitFailure = 1;
/// Bad usage or bad input: flags, CSV, --hyper, invalid options.
inline constexpr int kExitUsage = 2;

/// Prints "levgp: error: MESSAGE" on stderr and returns `code`.
int Fail(int code, const std::string& message);
void Warn(const std::string& message);

/// Flags shared by evaluate and fit.
struct DataArgs {
  std::string data;
  std::string inputs;
  std::string outputs;
  /// "auto": wendland when --hyper names a radius or --solver is cholmod or mumps, else se (dense
  /// up to LikelihoodOptions::full_scale_above samples, beyond it the nearest-neighbour model, or
  /// the full-scale approximation for tied demonstrations).
  std::string kernel = "auto";
  std::string hyper;
  std::string leverage_column;
  std::string modulation = "smooth";
  std::string solver = "auto";
  /// --inducing and --taper-neighbours of the full-scale approximation (FullScaleOptions).
  int inducing = FullScaleOptions().inducing_points;
  double taper_neighbours = FullScaleOptions().taper_neighbours;
  /// --mumps-min-samples: below it --solver mumps factorises with CHOLMOD on rank 0.
  int mumps_min_samples = LikelihoodOptions().mumps_min_samples;
  /// --probe-distance: support radii between samples of one probe colour (MUMPS's diag(K^-1)).
  double probe_distance = LikelihoodOptions().probe_distance;
  bool parallel_analysis = false;
  /// --neighbours and --prediction-neighbours of --solver vecchia (VecchiaOptions).
  int neighbours = VecchiaOptions().neighbours;
  int prediction_neighbours = VecchiaOptions().prediction_neighbours;
  /// One length scale per input dimension (hyperparameters scale1..scaleD in --hyper).
  bool ard = false;
  /// --max-memory: "2G", "512M", "1.5GiB", "unlimited"; empty: the library default.
  std::string max_memory;
};

/// Parses a --max-memory value into bytes: a positive number with an optional binary suffix
/// K, M, G, T (also KB/KiB, ...; powers of 1024) or none (bytes); "unlimited" or "none" gives
/// infinity. Errors name the flag and the value.
bool ParseMemoryLimit(const std::string& text, double* bytes, std::string* error);

/// The data named by DataArgs, read and checked.
struct LoadedData {
  Table table;
  std::vector<std::string> input_names;
  std::vector<std::string> output_names;
  Eigen::MatrixXd inputs;
  Eigen::MatrixXd outputs;
  /// From --leverage-column (checked to lie in [-1, 1]), else all ones; has_leverage says which.
  Eigen::VectorXd leverage;
  bool has_leverage = false;
  KernelType kernel_type = KernelType::kSquaredExponential;
  /// Matern's nu - 1/2 (matern12: 0, matern32: 1, matern52: 2).
  int kernel_smoothness = 1;
  /// --kernel auto without a radius or the CHOLMOD solver: the robust start compares the SE kernel
  /// with the Matern kernels on its inliers and keeps the likeliest.
  bool choose_kernel = false;
  Modulation modulation = Modulation::kSmooth;
  SolverType solver = SolverType::kAuto;
};

/// Reads the CSV, selects the columns and parses the enum flags. On failure prints the error and
/// returns false; the exit code is then kExitUsage.
bool LoadData(const DataArgs& args, LoadedData* data);
/// LoadData's reading done by the MPI ranks, each its part of the file (io/rank_data.h): the
/// samples' handle and, here, the leverage column (all ones without --leverage-column). On
/// failure prints LoadData's error and returns false (exit code kExitUsage).
bool ReadOnRanks(const DataArgs& args, const LoadedData& data, RankSamples* samples,
                 Eigen::VectorXd* leverage);
/// ReadOnRanks when *on_ranks, else LoadData; a data set of fewer than --mumps-min-samples (or
/// min_samples) rows read on the ranks is dropped there and read here instead (MUMPS would give
/// it to CHOLMOD on rank 0), and *on_ranks becomes false.
bool LoadDataOnRanksOrHere(const DataArgs& args, long long min_samples, bool* on_ranks,
                           LoadedData* data, RankSamples* samples);
/// Whether the --hyper spec names `key` (ApplyHyperSpec checks the spec itself).
bool HyperSpecNames(const std::string& spec, const std::string& key);
/// LoadData's flags without the data: the kernel, modulation and solver, the column names and
/// has_leverage; table, inputs, outputs and leverage stay empty.
bool ParseDataFlags(const DataArgs& args, LoadedData* data);

/// Sets the solvers' options from --inducing and --taper-neighbours (the full-scale approximation)
/// and --mumps-min-samples.
void ApplySolverFlags(const DataArgs& args, LikelihoodOptions* options);

/// Applies a --hyper spec ("g2=1,l2=0.04,w2=0.01"; Wendland:
/// "g2=..,radius=..,w2=..[,smoothness=k]") to *kernel, whose type decides the accepted keys. With
/// require_all, g2, the scale and w2 must all be given. Errors name the bad key or value.
bool ApplyHyperSpec(const std::string& spec, bool require_all, Kernel* kernel, std::string* error);

/// Fails early (before a long fit) when the directory of an output file does not exist or is not
/// writable.
bool CheckWritable(const std::string& path, std::string* error);

/// A JSON object built in insertion order and rendered as text (the tool writes its reports without
/// a JSON library: it links only the public levgp target). Doubles use 17 significant digits; NaN
/// and infinities become null.
class JsonObject {
 public:
  JsonObject& Add(const std::string& key, double value);
  JsonObject& Add(const std::string& key, int value);
  JsonObject& Add(const std::string& key, long long value);
  JsonObject& Add(const std::string& key, bool value);
  JsonObject& Add(const std::string& key, const char* value);
  JsonObject& Add(const std::string& key, const std::string& value);
  JsonObject& Add(const std::string& key, const Eigen::VectorXd& values);
  JsonObject& Add(const std::string& key, const std::vector<int>& values);
  JsonObject& Add(const std::string& key, const std::vector<std::string>& values);
  JsonObject& Add(const std::string& key, const JsonObject& object);
  /// Text with two-space indentation, starting at `indent`.
  std::string Dump(int indent = 0) const;

 private:
  struct Entry {
    std::string key;
    std::string value;  // Rendered JSON, or empty for a nested object.
    std::vector<JsonObject> nested;
  };
  std::vector<Entry> entries_;
};

/// The hyperparameters of a kernel as a JSON object keyed by their short names.
JsonObject HyperObject(const Kernel& kernel);
/// The robust start's kernel comparison (name -> log marginal likelihood on its inliers); empty
/// when it compared none.
JsonObject KernelLikelihoods(const RobustStart::Summary& robust);
/// What the nearest-neighbour fit did (--solver vecchia): per step the flags and the changes, the
/// final refits, and the blocked cross-validation's score of every kernel compared.
JsonObject VecchiaReport(const VecchiaFit::Summary& vecchia);

struct EvaluateArgs {
  DataArgs data;
  std::string gradient = "exact";
  int probes = 64;
  std::uint64_t seed = 1;
  std::string report;
};
int RunEvaluate(const EvaluateArgs& args);

struct FitArgs {
  DataArgs data;
  std::string regularizer = "l1";
  /// Empty: binary for the l1 regulariser, proximal otherwise.
  std::string method;
  /// Negative: the library default of the chosen method.
  double lambda = -1.0;
  bool fit_hyper = false;
  /// How fitted hyperparameters start: "robust" (RobustStart) or "plain" (maximum likelihood on
  /// all samples, then refits on the unflagged ones).
  std::string hyper_start = "robust";
  std::string start;  // Empty: "given" with --leverage-column, else "residual".
  std::uint64_t seed = 1;
  int max_iterations = 500;
  std::string gradient = "exact";
  int probes = 64;
  std::string tie_leverage_by;
  /// --mean: the prior mean, constant (each output's median) or linear (a plane in the inputs).
  std::string mean = "constant";
  std::string output_scale = "robust";
  std::string model;
  std::string report;
  /// --plot FILE.png: drawn after the model is saved, by the Python script levgp_plot.py (see
  /// RunFit), so that the CLI and levgp.plot_fit draw the same picture.
  std::string plot;
  bool quiet = false;
  /// --checkpoint FILE: written every checkpoint_interval seconds and when interrupted; resumed
  /// from when it exists. --resume FILE: resume from FILE (and keep checkpointing to --checkpoint).
  std::string checkpoint;
  double checkpoint_interval = 10.0;
  std::string resume;
};
int RunFit(const FitArgs& args);

/// How --plot runs the levgp Python package's plotting module (src/cli/plot.cc).
struct Plotter {
  std::string python;       ///< Interpreter: $LEVGP_PYTHON, else the one the build found.
  std::string python_path;  ///< Directory holding the levgp package (put on PYTHONPATH).
};
/// Finds the package next to the binary or in the install prefix and checks that it imports with
/// numpy and matplotlib; false and *error (naming what is missing) otherwise.
bool FindPlotter(Plotter* plotter, std::string* error);
/// Runs `python -m levgp.plotting ARGS...`; false and *error when it fails.
bool RunPlotter(const Plotter& plotter, const std::vector<std::string>& args, std::string* error);

/// Exit code of a command stopped by SIGINT or SIGTERM (128 + SIGINT, as shells report it).
inline constexpr int kExitInterrupted = 130;

/// SIGINT / SIGTERM for the lifetime of a scope (fit, predict, experiment): the handler only sets
/// a lock-free flag (async-signal-safe), which the library polls through its should_stop options
/// and the commands poll between their batches; a second signal gets the default action (the
/// user insists), which still leaves no partial output since every file is written to a
/// temporary name and renamed. Restores the previous handlers on destruction.
class InterruptScope {
 public:
  InterruptScope();
  ~InterruptScope();
  InterruptScope(const InterruptScope&) = delete;
  InterruptScope& operator=(const InterruptScope&) = delete;

 private:
  struct Saved;
  Saved* saved_;
};
/// True once SIGINT or SIGTERM arrived inside an InterruptScope. Thread-safe, cheap.
bool Interrupted();

struct PredictArgs {
  std::string model;
  std::string data;
  std::string out;
  bool mean_only = false;  ///< NAME_mean columns only: no solve per test point.
};
int RunPredict(const PredictArgs& args);

struct DemoArgs {
  std::uint64_t seed = 7;
  int sensors = 200;
  double outlier_share = 0.15;
};
int RunDemo(const DemoArgs& args);

struct ExperimentArgs {
  std::string kind;  ///< "field", "navigation" or "robustness".
  int runs = 0;      ///< 0: the experiment's default.
  int n = 0;         ///< Sensors (field) or trajectories (navigation); 0: the default.
  std::string outlier_rates;
  std::string methods;
  std::string out;
  int threads = 0;
  std::uint64_t seed = 1;
  std::string real;
  std::string kernel = "auto";
  bool fixed_hyper = false;
  bool isotropic = false;  ///< navigation: no ARD (NavigationExperimentOptions::ard = false).
  double taper_neighbours = 0.0;  ///< navigation: full-scale taper (0: the library's default).
  std::string solver = "auto";    ///< navigation: the leverage methods' solver.
  /// navigation: comma-separated DemonstrationFault names; empty: other-map.
  std::string outlier_kinds;
  std::string datasets_dir = "datasets";
  std::string export_example;
  bool quiet = false;
  /// robustness: comma-separated data sets, contamination types and rates; empty: the defaults.
  std::string datasets;
  std::string types;
  std::string rates;
};
int RunExperiment(const ExperimentArgs& args);

}  // namespace cli
}  // namespace levgp

#endif  // LEVGP_CLI_COMMANDS_H_
