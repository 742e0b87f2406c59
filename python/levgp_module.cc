// The levgp Python module: the public C++ API (include/levgp/) with numpy arrays in and out.
//
// Conventions, the same everywhere:
// - Enumerations are strings, spelled as on the command line ("se", "wendland", "binary", "l1",
// ...).
// - Matrices arrive as numpy arrays (any order, any float dtype; a 1-D array is one column) and are
//   converted once into the Eigen matrix the C++ API takes. Results are moved into numpy arrays
//   that own the C++ memory (no copy); properties of a model return copies (a view would dangle
//   when the model is fitted again).
// - The C++ functions report failure with a message; here the message becomes the exception text:
//   ValueError for bad input (options, shapes, hyperparameters, files), RuntimeError for numerical
//   failure (a factorisation that fails even with jitter, a non-finite objective).
// - Fit, Predict, Evaluate, model loading and field generation release the GIL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

using Options = LeveragedGP::Options;
using Summary = LeveragedGP::Summary;

// ---- enumerations as strings ----------------------------------------------------------------

template <typename Enum>
Enum ParseEnum(const std::string& text, const char* what, const char* expected) {
  Enum value;
  if (!FromString(text, &value)) {
    throw py::value_error(std::string("unknown ") + what + " '" + text + "' (expected " + expected +
                          ")");
  }
  return value;
}

Modulation ParseModulation(const std::string& t) {
  return ParseEnum<Modulation>(t, "modulation", "smooth or linear");
}
FitMethod ParseMethod(const std::string& t) {
  return ParseEnum<FitMethod>(t, "method", "binary, proximal or none");
}
Regularizer ParseRegularizer(const std::string& t) {
  return ParseEnum<Regularizer>(t, "regularizer", "l1, l2 or none");
}
StartRule ParseStart(const std::string& t) {
  return ParseEnum<StartRule>(t, "start rule", "residual, jitter or given");
}
SolverType ParseSolver(const std::string& t) {
  return ParseEnum<SolverType>(t, "solver", "dense, cholmod, full-scale, vecchia or auto");
}
GradientMethod ParseGradient(const std::string& t) {
  return ParseEnum<GradientMethod>(t, "gradient method", "exact or stochastic");
}

// ---- input checks (classification only: the messages are the C++ library's) ---------------------

bool AllFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

// True when Fit/Condition would refuse these arguments before any numerical work (LeveragedGP's
// Prepare and Condition checks); a failure after that is numerical.
bool InputsAcceptable(const LeveragedGP& model, const Eigen::MatrixXd& inputs,
                      const Eigen::MatrixXd& outputs) {
  if (inputs.rows() == 0 || inputs.cols() == 0 || outputs.cols() == 0) return false;
  if (inputs.rows() != outputs.rows()) return false;
  if (!AllFinite(inputs) || !AllFinite(outputs)) return false;
  if (!model.kernel().IsValid(static_cast<int>(inputs.cols()), nullptr)) return false;
  if (!model.options().IsValid(nullptr)) return false;
  const std::vector<int>& groups = model.options().groups;
  if (!groups.empty() && groups.size() != static_cast<size_t>(inputs.rows())) return false;
  return true;
}

[[noreturn]] void Throw(bool bad_input, const std::string& message) {
  if (bad_input) throw py::value_error(message);
  throw std::runtime_error(message);
}

void CheckKernel(const Kernel& kernel, int input_dim) {
  std::string error;
  if (!kernel.IsValid(input_dim, &error)) throw py::value_error(error);
}

// ---- options from keyword arguments
// --------------------------------------------------------------

// Applies keyword arguments as attributes of a bound object (the properties do the parsing), so
// that Options(lambda_=3) and options.lambda_ = 3 are one code path. Unknown names are a TypeError,
// as for any Python call.
template <typename T>
void ApplyKeywords(T* target, const py::kwargs& kwargs, const char* type_name) {
  py::object self = py::cast(target, py::return_value_policy::reference);
  for (const auto& item : kwargs) {
    const std::string key = py::cast<std::string>(item.first);
    if (!py::hasattr(self, key.c_str()) || key.rfind("_", 0) == 0) {
      throw py::type_error(std::string(type_name) + ": unknown option '" + key + "'");
    }
    py::setattr(self, key.c_str(), item.second);
  }
}

// Options(**kwargs), with the command line's defaults for an unnamed method: a regulariser other
// than l1 needs PLM (the flip search optimises the l1 objective; it ties groups itself).
void ApplyOptionKeywords(Options* options, const py::kwargs& kwargs) {
  ApplyKeywords(options, kwargs, "Options");
  if (!kwargs.contains("method") && options->optimizer.regularizer != Regularizer::kL1) {
    options->method = FitMethod::kProximal;
  }
  if (options->method == FitMethod::kBinary && options->optimizer.regularizer != Regularizer::kL1) {
    throw py::value_error(std::string("method binary needs regularizer l1 (got ") +
                          ToString(options->optimizer.regularizer) + ")");
  }
}

Options MakeOptions(const py::kwargs& kwargs) {
  Options options;
  ApplyOptionKeywords(&options, kwargs);
  return options;
}

FieldOptions MakeFieldOptions(const py::kwargs& kwargs) {
  FieldOptions options;
  ApplyKeywords(&options, kwargs, "FieldOptions");
  return options;
}

// ---- conversions
// -----------------------------------------------------------------------------------

py::dict Hyperparameters(const Kernel& kernel) {
  py::dict d;
  const std::vector<std::string> names = kernel.HyperparameterNames();
  const Eigen::VectorXd log_hyper = kernel.LogHyperparameters();
  for (size_t i = 0; i < names.size(); ++i) {
    d[py::str(names[i])] = std::exp(log_hyper[static_cast<Eigen::Index>(i)]);
  }
  return d;
}

std::string KernelRepr(const Kernel& kernel) {
  std::string s = std::string("Kernel.") + ToString(kernel.type()) + "(";
  const std::vector<std::string> names = kernel.HyperparameterNames();
  const Eigen::VectorXd log_hyper = kernel.LogHyperparameters();
  for (size_t i = 0; i < names.size(); ++i) {
    if (i) s += ", ";
    s += names[i] + "=" + FormatDouble(std::exp(log_hyper[static_cast<Eigen::Index>(i)]));
  }
  if (kernel.type() == KernelType::kWendland) {
    s += ", smoothness=" + std::to_string(kernel.smoothness());
  }
  if (kernel.type() == KernelType::kMatern) s += ", nu=" + FormatDouble(kernel.smoothness() + 0.5);
  return s + ")";
}

py::dict MetadataDict(const ModelMetadata& meta) {
  py::dict d;
  d["input_columns"] = meta.input_columns;
  d["output_columns"] = meta.output_columns;
  d["description"] = meta.description;
  return d;
}

py::tuple PredictTuple(Prediction&& p) {
  return py::make_tuple(py::cast(std::move(p.mean)), py::cast(std::move(p.variance)),
                        py::cast(std::move(p.noisy_variance)));
}

// ---- LeveragedGP -------------------------------------------------------------------------------

Summary Fit(LeveragedGP* model, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
            const std::optional<Eigen::VectorXd>& initial_leverage, const py::kwargs& kwargs) {
  if (kwargs.size() > 0) {
    Options options = model->options();
    ApplyOptionKeywords(&options, kwargs);
    *model = LeveragedGP(model->kernel(), options);
  }
  if (model->options().start == StartRule::kGiven && !initial_leverage) {
    throw py::value_error("start 'given' needs initial_leverage (the starting leverages)");
  }
  const bool acceptable = InputsAcceptable(*model, inputs, outputs);
  Summary summary;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = model->Fit(inputs, outputs, &summary,
                    initial_leverage ? *initial_leverage : Eigen::VectorXd());
  }
  if (!ok) Throw(!acceptable, summary.message);
  return summary;
}

void Condition(LeveragedGP* model, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
               const Eigen::VectorXd& leverage) {
  const bool acceptable =
      InputsAcceptable(*model, inputs, outputs) && leverage.size() == inputs.rows() &&
      leverage.allFinite() &&
      (leverage.size() == 0 || (leverage.minCoeff() >= -1.0 && leverage.maxCoeff() <= 1.0));
  std::string error;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = model->Condition(inputs, outputs, leverage, &error);
  }
  if (!ok) Throw(!acceptable, error);
}

py::tuple Predict(const LeveragedGP& model, const Eigen::MatrixXd& test_inputs) {
  Prediction prediction;
  std::string error;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = model.Predict(test_inputs, &prediction, &error);
  }
  // Predict has no numerical failure mode: it solves with the factor of the last fit.
  if (!ok) throw py::value_error(error);
  return PredictTuple(std::move(prediction));
}

ModelMetadata Metadata(const std::optional<std::vector<std::string>>& input_columns,
                       const std::optional<std::vector<std::string>>& output_columns,
                       const std::string& description) {
  ModelMetadata meta;
  if (input_columns) meta.input_columns = *input_columns;
  if (output_columns) meta.output_columns = *output_columns;
  meta.description = description;
  return meta;
}

void Save(const LeveragedGP& model, const std::string& path,
          const std::optional<std::vector<std::string>>& input_columns,
          const std::optional<std::vector<std::string>>& output_columns,
          const std::string& description) {
  const ModelMetadata meta = Metadata(input_columns, output_columns, description);
  std::string error;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = SaveModel(model, meta, path, &error);
  }
  if (!ok) throw py::value_error(error);
}

std::pair<std::unique_ptr<LeveragedGP>, ModelMetadata> Load(const std::string& path) {
  std::unique_ptr<LeveragedGP> model;
  ModelMetadata meta;
  std::string error;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = LoadModel(path, &model, &meta, &error);
  }
  if (!ok) throw py::value_error(error);
  return {std::move(model), std::move(meta)};
}

// ---- MarginalLikelihood
// --------------------------------------------------------------------------

std::unique_ptr<MarginalLikelihood> MakeLikelihood(
    const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, const Kernel& kernel,
    const std::string& modulation, const std::string& solver, const std::string& gradient,
    int probes, std::uint64_t seed, int threads, int dense_below) {
  if (inputs.rows() == 0) throw py::value_error("no training samples");
  if (inputs.cols() == 0) throw py::value_error("no input columns");
  if (outputs.cols() == 0) throw py::value_error("no output columns");
  if (inputs.rows() != outputs.rows()) {
    throw py::value_error(std::to_string(inputs.rows()) + " input rows but " +
                          std::to_string(outputs.rows()) + " output rows");
  }
  if (!AllFinite(inputs)) throw py::value_error("inputs contain a non-finite value");
  if (!AllFinite(outputs)) throw py::value_error("outputs contain a non-finite value");
  CheckKernel(kernel, static_cast<int>(inputs.cols()));
  LikelihoodOptions options;
  options.solver = ParseSolver(solver);
  options.gradient = ParseGradient(gradient);
  options.probes = probes;
  options.seed = seed;
  options.threads = threads;
  options.dense_below = dense_below;
  std::string error;
  if (!options.IsValid(&error)) throw py::value_error(error);
  py::gil_scoped_release release;
  return std::make_unique<MarginalLikelihood>(inputs, outputs, kernel, ParseModulation(modulation),
                                              options);
}

LikelihoodEvaluation Evaluate(MarginalLikelihood* likelihood,
                              const std::optional<Eigen::VectorXd>& leverage,
                              bool leverage_gradient, bool hyper_gradient) {
  const Eigen::VectorXd g = leverage ? *leverage : Eigen::VectorXd::Ones(likelihood->num_samples());
  if (g.size() != likelihood->num_samples()) {
    throw py::value_error("need one leverage per sample (" +
                          std::to_string(likelihood->num_samples()) + "), got " +
                          std::to_string(g.size()));
  }
  if (!g.allFinite() || g.minCoeff() < -1.0 || g.maxCoeff() > 1.0) {
    throw py::value_error("leverages must lie in [-1, 1]");
  }
  LikelihoodEvaluation evaluation;
  std::string error;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = likelihood->Evaluate(g, leverage_gradient, hyper_gradient, &evaluation, &error);
  }
  if (!ok) throw std::runtime_error(error);
  return evaluation;
}

}  // namespace

// ---- the module
// --------------------------------------------------------------------------------------

// One dict per (method, rate) of an experiment's summary: the mean and the standard error
// ("<metric>_se") of each metric, named in the summary's order.
py::list SummaryDicts(const std::vector<SummaryRow>& summary,
                      const std::vector<std::string>& metrics) {
  py::list rows;
  for (const SummaryRow& row : summary) {
    py::dict entry;
    entry["method"] = row.method;
    entry["outlier_rate"] = row.outlier_rate;
    entry["runs"] = row.runs;
    entry["failures"] = row.failures;
    for (size_t k = 0; k < row.mean.size() && k < metrics.size(); ++k) {
      entry[metrics[k].c_str()] = row.mean[k];
      entry[(metrics[k] + "_se").c_str()] = row.standard_error[k];
    }
    rows.append(entry);
  }
  return rows;
}

// ---- the navigation experiment
// ----------------------------------------------------------------------

std::vector<std::string> FaultNames(const std::vector<DemonstrationFault>& faults) {
  std::vector<std::string> names;
  for (DemonstrationFault f : faults) names.push_back(ToString(f));
  return names;
}

std::vector<DemonstrationFault> FaultsFromNames(const std::vector<std::string>& names) {
  std::vector<DemonstrationFault> faults;
  for (const std::string& name : names) {
    DemonstrationFault f;
    if (!DemonstrationFaultFromString(name, &f)) {
      throw py::value_error("unknown outlier kind '" + name +
                            "' (known: other-map, novice, adversary)");
    }
    faults.push_back(f);
  }
  if (faults.empty()) throw py::value_error("outlier_kinds must name at least one kind");
  return faults;
}

py::array_t<bool> BoolArray(const std::vector<bool>& flags) {
  py::array_t<bool> a(static_cast<py::ssize_t>(flags.size()));
  auto r = a.mutable_unchecked<1>();
  for (size_t i = 0; i < flags.size(); ++i) r(static_cast<py::ssize_t>(i)) = flags[i];
  return a;
}

// A Python callable states (n, 3) -> actions (n, 2) as a Policy; Rollout runs with the GIL held.
Policy PythonPolicy(const py::function& function) {
  return [function](const Eigen::MatrixXd& states, Eigen::MatrixXd* actions, std::string* error) {
    try {
      *actions = py::cast<Eigen::MatrixXd>(function(states));
    } catch (const py::error_already_set& e) {
      *error = std::string("the policy raised: ") + e.what();
      return false;
    } catch (const py::cast_error&) {
      *error = "the policy must return an (n, 2) array of floats";
      return false;
    }
    if (actions->rows() != states.rows() || actions->cols() != 2) {
      *error = "the policy returned a " + std::to_string(actions->rows()) + " x " +
               std::to_string(actions->cols()) + " array for " + std::to_string(states.rows()) +
               " states (need n x 2: v, w)";
      return false;
    }
    return true;
  };
}

void DefineNavigation(py::module_& m) {
  py::class_<NavigationOptions>(m, "NavigationOptions",
                                "The planar-navigation problem (the paper's Fig. 6-7 set-up).")
      .def(py::init([](const py::kwargs& kwargs) {
        NavigationOptions options;
        ApplyKeywords(&options, kwargs, "NavigationOptions");
        return options;
      }))
      .def_readwrite("trajectories", &NavigationOptions::trajectories)
      .def_readwrite("steps", &NavigationOptions::steps, "State-action pairs per trajectory.")
      .def_readwrite("outlier_rate", &NavigationOptions::outlier_rate)
      .def_readwrite("other_maps", &NavigationOptions::other_maps)
      .def_property(
          "outlier_kinds", [](const NavigationOptions& o) { return FaultNames(o.outlier_kinds); },
          [](NavigationOptions& o, const std::vector<std::string>& names) {
            o.outlier_kinds = FaultsFromNames(names);
          },
          "Kinds of bad demonstrations, taken in turn: other-map, novice, adversary.")
      .def_readwrite("length_scale", &NavigationOptions::length_scale)
      .def_readwrite("evaluation_starts", &NavigationOptions::evaluation_starts)
      .def_readwrite("horizon", &NavigationOptions::horizon)
      .def_property(
          "lookahead", [](const NavigationOptions& o) { return o.unicycle.lookahead; },
          [](NavigationOptions& o, int v) { o.unicycle.lookahead = v; },
          "Depth of the expert's exhaustive search.")
      .def_readwrite("seed", &NavigationOptions::seed);
  py::class_<NavigationProblem>(m, "NavigationProblem")
      .def_property_readonly(
          "reward", [](const NavigationProblem& p) { return p.reward.values(); },
          "Reward on the map's nodes: reward[a, b] at x = a / (rows - 1), y = b / (cols - 1).")
      .def_readonly("states", &NavigationProblem::states, "(n, 3) x, y, heading.")
      .def_readonly("actions", &NavigationProblem::actions, "(n, 2) v, w.")
      .def_readonly("trajectory", &NavigationProblem::trajectory, "Trajectory id per sample.")
      .def_property_readonly("is_outlier",
                             [](const NavigationProblem& p) { return BoolArray(p.is_outlier); })
      .def_readonly("starts", &NavigationProblem::starts, "(100, 3) evaluation starts.");
  m.def(
      "make_navigation_problem",
      [](const std::optional<NavigationOptions>& options, const py::kwargs& kwargs) {
        NavigationOptions o = options ? *options : NavigationOptions();
        ApplyKeywords(&o, kwargs, "NavigationOptions");
        if (o.trajectories < 1 || o.steps < 1 || o.evaluation_starts < 1 || o.horizon < 1 ||
            o.other_maps < 1 || o.unicycle.lookahead < 1)
          throw py::value_error("navigation counts must be >= 1");
        if (!(o.outlier_rate >= 0.0 && o.outlier_rate < 1.0))
          throw py::value_error("outlier_rate must lie in [0, 1)");
        py::gil_scoped_release release;
        return MakeNavigationProblem(o);
      },
      py::arg("options") = py::none(),
      "A deterministic navigation problem; keyword arguments as NavigationOptions.");
  m.def("policy_features", &PolicyFeatures, py::arg("states"),
        "Policy inputs (x, y, cos heading, sin heading) of states (n, 3).");
  m.def(
      "navigation_return",
      [](const NavigationProblem& problem, const std::optional<py::function>& policy, int horizon,
         bool return_paths, const std::optional<NavigationOptions>& options) -> py::object {
        if (horizon < 1) throw py::value_error("horizon must be >= 1");
        const UnicycleOptions unicycle = options ? options->unicycle : UnicycleOptions();
        double mean_return = 0.0;
        std::vector<std::vector<UnicycleState>> paths;
        std::string error;
        const Policy p = policy ? PythonPolicy(*policy) : ExpertPolicy(problem.reward, unicycle);
        if (!Rollout(problem.reward, p, problem.starts, horizon, unicycle, &mean_return,
                     return_paths ? &paths : nullptr, &error))
          throw py::value_error(error);
        if (!return_paths) return py::float_(mean_return);
        py::list out;
        for (const auto& path : paths) {
          Eigen::MatrixXd states(static_cast<Eigen::Index>(path.size()), 3);
          for (size_t s = 0; s < path.size(); ++s)
            states.row(static_cast<Eigen::Index>(s)) << path[s].x, path[s].y, path[s].heading;
          out.append(states);
        }
        return py::make_tuple(mean_return, out);
      },
      py::arg("problem"), py::arg("policy") = py::none(), py::arg("horizon") = 10,
      py::arg("return_paths") = false, py::arg("options") = py::none(),
      "Mean discounted return from problem.starts of policy (states (n, 3) -> actions (n, 2), "
      "clipped to the control ranges), or of the expert when policy is None (with the look-ahead "
      "of options, the problem's NavigationOptions); with return_paths also the (horizon + 1, 3) "
      "states of each start.");
  m.def(
      "run_navigation_experiment",
      [](int runs, const std::vector<double>& outlier_rates, int trajectories,
         const std::vector<std::string>& methods, const std::vector<std::string>& outlier_kinds,
         bool ard, std::uint64_t seed, int threads, const std::string& out_dir) {
        NavigationExperimentOptions options;
        options.runs = runs;
        options.outlier_rates = outlier_rates;
        options.problem.trajectories = trajectories;
        options.problem.outlier_kinds = FaultsFromNames(outlier_kinds);
        options.methods = methods;
        options.ard = ard;
        options.seed = seed;
        options.threads = threads;
        options.out_dir = out_dir;
        options.progress = false;
        NavigationExperimentResult result;
        std::string error;
        bool ok;
        {
          py::gil_scoped_release release;
          ok = RunNavigationExperiment(options, &result, &error);
        }
        if (!ok) throw py::value_error(error);
        return SummaryDicts(result.summary,
                            {"expected_reward", "sparsity", "recall", "precision", "seconds",
                             "trajectory_recall", "trajectory_precision"});
      },
      py::arg("runs") = 5, py::arg("outlier_rates") = std::vector<double>{0.0, 0.1, 0.2},
      py::arg("trajectories") = 50, py::arg("methods") = std::vector<std::string>(),
      py::arg("outlier_kinds") = std::vector<std::string>{"other-map"}, py::arg("ard") = true,
      py::arg("seed") = 1, py::arg("threads") = 0, py::arg("out_dir") = std::string(),
      "The navigation experiment (docs/experiments.md), as `levgp experiment navigation`; "
      "returns the summary rows (the row 'Expert' has expected_reward only).");
}

void DefineModule(py::module_& m) {
  m.doc() =
      "Leveraged Gaussian processes (Choi, Lee and Oh, ICRA 2016): robust regression in which "
      "every "
      "training sample carries a leverage in [0, 1] that modulates the kernel (Eq. 2).";
  m.attr("__version__") = Version();
  m.def("version", &Version, "The version of the linked levgp library.");
  m.attr("MODEL_FORMAT") = kModelFormat;
  m.attr("MODEL_FORMAT_VERSION") = kModelFormatVersion;

  // Kernel
  // ------------------------------------------------------------------------------------------
  py::class_<Kernel>(
      m, "Kernel",
      "A radial base kernel with its hyperparameters (all positive; optimised in log "
      "space in the order of hyperparameter_names).")
      .def_static(
          "se",
          [](double signal_variance, double length_scale2, double noise_variance) {
            Kernel k = Kernel::SquaredExponential(signal_variance, length_scale2, noise_variance);
            CheckKernel(k, 0);
            return k;
          },
          py::arg("signal_variance") = 1.0, py::arg("length_scale2") = 1.0,
          py::arg("noise_variance") = 0.01,
          "Squared exponential, Eq. (3): g2 exp(-0.5 |x - x'|^2 / l2); dense K.")
      .def_static(
          "wendland",
          [](double signal_variance, double support_radius, double noise_variance, int smoothness) {
            Kernel k =
                Kernel::Wendland(signal_variance, support_radius, noise_variance, smoothness);
            CheckKernel(k, 0);
            return k;
          },
          py::arg("signal_variance") = 1.0, py::arg("support_radius") = 1.0,
          py::arg("noise_variance") = 0.01, py::arg("smoothness") = 1,
          "Compactly supported Wendland kernel (smoothness 0..3); sparse K (CHOLMOD) for large n.")
      .def_static(
          "matern",
          [](double signal_variance, double length_scale2, double noise_variance, double nu) {
            if (nu != 0.5 && nu != 1.5 && nu != 2.5)
              throw py::value_error("Matern nu must be 0.5, 1.5 or 2.5");
            Kernel k = Kernel::Matern(signal_variance, length_scale2, noise_variance,
                                      static_cast<int>(nu));
            CheckKernel(k, 0);
            return k;
          },
          py::arg("signal_variance") = 1.0, py::arg("length_scale2") = 1.0,
          py::arg("noise_variance") = 0.01, py::arg("nu") = 1.5,
          "Matern kernel with nu = 0.5 (exponential), 1.5 or 2.5, r = |x - x'| / sqrt(l2); dense "
          "K, or the full-scale approximation for large n. Rough fields fit it better than SE.")
      .def_static(
          "initial",
          [](const std::string& type, const Eigen::MatrixXd& inputs,
             const Eigen::MatrixXd& outputs) {
            if (inputs.rows() == 0 || inputs.rows() != outputs.rows()) {
              throw py::value_error("inputs and outputs need the same, non-zero number of rows");
            }
            KernelType kernel_type;
            int smoothness = 1;
            if (!KernelFromName(type, &kernel_type, &smoothness)) {
              throw py::value_error("unknown kernel '" + type +
                                    "' (expected se, matern12, matern32, matern52 or wendland)");
            }
            return InitialKernel(kernel_type, inputs, outputs, smoothness);
          },
          py::arg("type"), py::arg("inputs"), py::arg("outputs"),
          "A data-driven starting kernel (InitialKernel): g2 = var(y), w2 = var(y)/10, length "
          "scale "
          "a tenth of the inputs' diameter.")
      .def_property_readonly("type",
                             [](const Kernel& k) { return std::string(ToString(k.type())); })
      .def_property_readonly("smoothness", &Kernel::smoothness)
      .def_property_readonly("name", &Kernel::Name,
                             "se, wendland, matern12, matern32 or matern52 (as --kernel).")
      .def_property("signal_variance", &Kernel::signal_variance, &Kernel::set_signal_variance)
      .def_property("length_scale2", &Kernel::length_scale2, &Kernel::set_length_scale2)
      .def_property("support_radius", &Kernel::support_radius, &Kernel::set_support_radius)
      .def_property("noise_variance", &Kernel::noise_variance, &Kernel::set_noise_variance)
      .def_property("input_scales", &Kernel::input_scales, &Kernel::set_input_scales,
                    "ARD: one positive factor per input dimension ([] = off).")
      .def_property_readonly("hyperparameter_names", &Kernel::HyperparameterNames)
      .def_property_readonly("hyperparameters", &Hyperparameters,
                             "{short name: value}, e.g. {'g2': 1.0, 'l2': 0.01, 'w2': 0.01}.")
      .def_property("log_hyperparameters", &Kernel::LogHyperparameters,
                    [](Kernel& k, const Eigen::VectorXd& v) {
                      if (v.size() != k.NumHyperparameters()) {
                        throw py::value_error("need " + std::to_string(k.NumHyperparameters()) +
                                              " log hyperparameters, got " +
                                              std::to_string(v.size()));
                      }
                      k.SetLogHyperparameters(v);
                    })
      .def(
          "validate", [](const Kernel& k, int input_dim) { CheckKernel(k, input_dim); },
          py::arg("input_dim") = 0, "Raises ValueError naming the first invalid hyperparameter.")
      .def(
          "evaluate",
          [](const Kernel& k, const Eigen::VectorXd& x, const Eigen::VectorXd& y) {
            if (x.size() != y.size()) throw py::value_error("points of different dimensions");
            return k.Evaluate(x.data(), y.data(), static_cast<int>(x.size()));
          },
          py::arg("x"), py::arg("y"), "k_psd(x, y) (no modulation, no noise).")
      // Pickling (scikit-learn clones and pickles fitted estimators): the type, the smoothness,
      // the ARD scales and the log hyperparameters, which rebuild the kernel bit for bit.
      .def(py::pickle(
          [](const Kernel& k) {
            return py::make_tuple(std::string(ToString(k.type())), k.smoothness(), k.input_scales(),
                                  k.LogHyperparameters());
          },
          [](const py::tuple& state) {
            KernelType type;
            if (state.size() != 4 || !FromString(state[0].cast<std::string>(), &type))
              throw py::value_error("invalid Kernel pickle state");
            Kernel k = Kernel::Of(type, 1.0, 1.0, 1.0, state[1].cast<int>());
            k.set_input_scales(state[2].cast<std::vector<double>>());
            const Eigen::VectorXd log_hyper = state[3].cast<Eigen::VectorXd>();
            if (log_hyper.size() != k.NumHyperparameters())
              throw py::value_error("invalid Kernel pickle state");
            k.SetLogHyperparameters(log_hyper);
            return k;
          }))
      .def("__repr__", &KernelRepr);

  // Options
  // -----------------------------------------------------------------------------------------
  py::class_<Options>(
      m, "Options",
      "LeveragedGP options. Options(**kwargs) sets any of the properties; with a "
      "regularizer other than l1 (or groups) and no method, the method is proximal.")
      .def(py::init(&MakeOptions))
      .def_property(
          "modulation", [](const Options& o) { return std::string(ToString(o.modulation)); },
          [](Options& o, const std::string& t) { o.modulation = ParseModulation(t); },
          "'smooth' (Eq. 2, default) or 'linear' (Eq. 1).")
      .def_property(
          "method", [](const Options& o) { return std::string(ToString(o.method)); },
          [](Options& o, const std::string& t) { o.method = ParseMethod(t); },
          "'binary' (flip search, default), 'proximal' (the paper's PLM, Eq. 11) or 'none' "
          "(the plain GP: leverages fixed at 1, hyperparameters by maximum likelihood on all "
          "samples).")
      .def_property(
          "regularizer",
          [](const Options& o) { return std::string(ToString(o.optimizer.regularizer)); },
          [](Options& o, const std::string& t) { o.optimizer.regularizer = ParseRegularizer(t); },
          "'l1' (the paper's), 'l2' or 'none' (proximal method).")
      .def_property(
          "lambda_",
          [](const Options& o) {
            return o.method == FitMethod::kBinary ? o.binary.lambda : o.optimizer.lambda;
          },
          [](Options& o, double v) { o.optimizer.lambda = o.binary.lambda = v; },
          "Regulariser weight (a log-likelihood gain per flagged sample); sets both methods'.")
      .def_property(
          "start", [](const Options& o) { return std::string(ToString(o.start)); },
          [](Options& o, const std::string& t) { o.start = ParseStart(t); },
          "'residual' (default), 'jitter' or 'given' (fit's initial_leverage).")
      .def_readwrite("start_threshold", &Options::start_threshold)
      .def_readwrite("start_jitter", &Options::start_jitter)
      .def_readwrite("seed", &Options::seed)
      .def_readwrite("center_outputs", &Options::center_outputs)
      .def_property(
          "mean", [](const Options& o) { return std::string(ToString(o.mean)); },
          [](Options& o, const std::string& t) {
            o.mean = ParseEnum<MeanFunction>(t, "mean", "constant or linear");
          },
          "'constant' (each output's median, default) or 'linear' (a plane in the inputs by "
          "least absolute deviations; the GP models what it leaves).")
      .def_property(
          "output_scale", [](const Options& o) { return std::string(ToString(o.output_scale)); },
          [](Options& o, const std::string& t) {
            o.output_scale =
                ParseEnum<OutputScale>(t, "output_scale", "robust, standard or shared");
          },
          "With several outputs: 'robust' (default; each output its own scale, 1.4826 MAD), "
          "'standard' (mean and standard deviation, scikit-learn's normalize_y) or 'shared'.")
      .def_readwrite("fit_hyperparameters", &Options::fit_hyperparameters)
      .def_readwrite("max_alternations", &Options::max_alternations)
      .def_readwrite("alternation_tolerance", &Options::alternation_tolerance)
      .def_readwrite("groups", &Options::groups, "One group id per sample (tied leverages).")
      .def_readwrite("robust_start", &Options::robust_start,
                     "Fitted hyperparameters from RobustStart (trimmed maximum likelihood; "
                     "default) instead of maximum likelihood on all samples.")
      .def_readwrite("robust_search", &Options::robust_search,
                     "Refine the robust start's flags by the binary flip search.")
      .def_property(
          "flag_threshold", [](const Options& o) { return o.robust.flag_threshold; },
          [](Options& o, double v) { o.robust.flag_threshold = v; },
          "Robust standard deviations beyond which the robust start flags a sample (4.81: a "
          "Student-t clean law of 8 degrees of freedom at a false-alarm rate of 1e-3).")
      .def_property(
          "final_refit", [](const Options& o) { return o.robust.final_refit; },
          [](Options& o, bool v) { o.robust.final_refit = v; },
          "Refit the kernel on the final inliers alone and recompute the flags (default True).")
      .def_property(
          "block_neighbours", [](const Options& o) { return o.robust.block_neighbours; },
          [](Options& o, int v) { o.robust.block_neighbours = v; },
          "Nearest inliers left out with each sample for its block residual (20; 0: off).")
      .def_property(
          "kernel_candidates",
          [](const Options& o) {
            std::vector<std::string> names;
            for (const Kernel& k : o.robust.kernel_candidates) names.push_back(k.Name());
            return names;
          },
          [](Options& o, const std::vector<std::string>& names) {
            o.robust.kernel_candidates.clear();
            for (const std::string& name : names) {
              KernelType type;
              int smoothness = 1;
              if (!KernelFromName(name, &type, &smoothness))
                throw py::value_error("unknown kernel '" + name +
                                      "' (expected se, matern12, matern32, matern52 or wendland)");
              o.robust.kernel_candidates.push_back(Kernel::Of(type, 1.0, 1.0, 1.0, smoothness));
            }
          },
          "Kernels (names) the robust start compares with its own on its inliers, keeping the "
          "likeliest; `levgp fit --kernel auto` uses matern12, matern32, matern52.")
      .def_property(
          "fixed", [](const Options& o) { return o.hyperparameter_fit.fixed; },
          [](Options& o, const std::vector<std::string>& v) { o.hyperparameter_fit.fixed = v; },
          "Hyperparameters (short names) held fixed when fit_hyperparameters.")
      .def_property(
          "solver", [](const Options& o) { return std::string(ToString(o.likelihood.solver)); },
          [](Options& o, const std::string& t) { o.likelihood.solver = ParseSolver(t); },
          "'auto' (default: se, matern dense up to full_scale_above samples, beyond it vecchia, or "
          "full-scale with groups), "
          "'dense', 'cholmod', 'full-scale' or 'vecchia' (nearest neighbours).")
      .def_property(
          "inducing_points",
          [](const Options& o) { return o.likelihood.full_scale.inducing_points; },
          [](Options& o, int v) { o.likelihood.full_scale.inducing_points = v; },
          "Full-scale approximation: inducing points of the low rank (400).")
      .def_property(
          "taper_neighbours",
          [](const Options& o) { return o.likelihood.full_scale.taper_neighbours; },
          [](Options& o, double v) { o.likelihood.full_scale.taper_neighbours = v; },
          "Full-scale approximation: mean neighbours inside the taper (50).")
      .def_property(
          "neighbours", [](const Options& o) { return o.likelihood.vecchia.neighbours; },
          [](Options& o, int v) { o.likelihood.vecchia.neighbours = v; },
          "solver 'vecchia': earlier samples each sample is conditioned on (15).")
      .def_property(
          "prediction_neighbours",
          [](const Options& o) { return o.likelihood.vecchia.prediction_neighbours; },
          [](Options& o, int v) { o.likelihood.vecchia.prediction_neighbours = v; },
          "solver 'vecchia': training samples each prediction is kriged from (200).")
      .def_property(
          "full_scale_above", [](const Options& o) { return o.likelihood.full_scale_above; },
          [](Options& o, int v) { o.likelihood.full_scale_above = v; },
          "auto: SE and Matern kernels are dense up to this many samples (5000).")
      .def_property(
          "threads", [](const Options& o) { return o.likelihood.threads; },
          [](Options& o, int v) { o.likelihood.threads = v; }, "OpenMP threads (0 = default).")
      .def_property(
          "max_iterations", [](const Options& o) { return o.optimizer.max_iterations; },
          [](Options& o, int v) { o.optimizer.max_iterations = v; }, "PLM iterations.")
      .def_property(
          "noise_stages", [](const Options& o) { return o.binary.noise_stages; },
          [](Options& o, int v) { o.binary.noise_stages = v; },
          "Stages of the flip search's noise continuation (1 = none).")
      .def(
          "validate",
          [](const Options& o) {
            std::string error;
            if (!o.IsValid(&error)) throw py::value_error(error);
          },
          "Raises ValueError naming the first invalid field.");

  // Summaries
  // ---------------------------------------------------------------------------------------
  py::class_<LeverageOptimizer::Summary>(m, "ProximalSummary")
      .def_property_readonly(
          "termination",
          [](const LeverageOptimizer::Summary& s) { return std::string(ToString(s.termination)); })
      .def_readonly("message", &LeverageOptimizer::Summary::message)
      .def_readonly("iterations", &LeverageOptimizer::Summary::iterations)
      .def_readonly("evaluations", &LeverageOptimizer::Summary::evaluations)
      .def_readonly("initial_objective", &LeverageOptimizer::Summary::initial_objective)
      .def_readonly("final_objective", &LeverageOptimizer::Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood",
                    &LeverageOptimizer::Summary::final_log_marginal_likelihood)
      .def_readonly("sparsity", &LeverageOptimizer::Summary::sparsity)
      .def_readonly("seconds", &LeverageOptimizer::Summary::seconds)
      .def_property_readonly("objective_trace",
                             [](const LeverageOptimizer::Summary& s) {
                               std::vector<double> t;
                               for (const auto& r : s.trace) t.push_back(r.objective);
                               return t;
                             })
      .def("brief_report", &LeverageOptimizer::Summary::BriefReport)
      .def("full_report", &LeverageOptimizer::Summary::FullReport)
      .def("__repr__", &LeverageOptimizer::Summary::BriefReport);
  py::class_<BinaryLeverageSearch::Summary>(m, "BinarySummary")
      .def_readonly("success", &BinaryLeverageSearch::Summary::success)
      .def_readonly("message", &BinaryLeverageSearch::Summary::message)
      .def_readonly("rounds", &BinaryLeverageSearch::Summary::rounds)
      .def_readonly("flips", &BinaryLeverageSearch::Summary::flips)
      .def_readonly("rejected_batches", &BinaryLeverageSearch::Summary::rejected_batches)
      .def_readonly("initial_objective", &BinaryLeverageSearch::Summary::initial_objective)
      .def_readonly("final_objective", &BinaryLeverageSearch::Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood",
                    &BinaryLeverageSearch::Summary::final_log_marginal_likelihood)
      .def_readonly("flagged", &BinaryLeverageSearch::Summary::flagged)
      .def_readonly("seconds", &BinaryLeverageSearch::Summary::seconds)
      .def_readonly("objective_trace", &BinaryLeverageSearch::Summary::objective_trace)
      .def("brief_report", &BinaryLeverageSearch::Summary::BriefReport)
      .def("__repr__", &BinaryLeverageSearch::Summary::BriefReport);
  py::class_<HyperparameterFit::Summary>(m, "HyperparameterSummary")
      .def_readonly("converged", &HyperparameterFit::Summary::converged)
      .def_readonly("message", &HyperparameterFit::Summary::message)
      .def_readonly("iterations", &HyperparameterFit::Summary::iterations)
      .def_readonly("initial_log_marginal_likelihood",
                    &HyperparameterFit::Summary::initial_log_marginal_likelihood)
      .def_readonly("final_log_marginal_likelihood",
                    &HyperparameterFit::Summary::final_log_marginal_likelihood)
      .def_readonly("seconds", &HyperparameterFit::Summary::seconds)
      .def("brief_report", &HyperparameterFit::Summary::BriefReport)
      .def("__repr__", &HyperparameterFit::Summary::BriefReport);
  py::class_<RobustStart::Summary>(m, "RobustStartSummary")
      .def_readonly("success", &RobustStart::Summary::success)
      .def_readonly("message", &RobustStart::Summary::message)
      .def_readonly("steps", &RobustStart::Summary::steps)
      .def_readonly("samples", &RobustStart::Summary::samples)
      .def_readonly("flagged", &RobustStart::Summary::flagged)
      .def_readonly("noise_correction", &RobustStart::Summary::noise_correction)
      .def_readonly("on_every_sample", &RobustStart::Summary::on_every_sample)
      .def_readonly("final_refits", &RobustStart::Summary::final_refits,
                    "refits on the final inliers (Options.robust.final_refit)")
      .def_readonly("final_changed", &RobustStart::Summary::final_changed)
      .def_readonly("flag_rule", &RobustStart::Summary::flag_rule,
                    "the flags' threshold and the clean law it assumes")
      .def_readonly("scores", &RobustStart::Summary::scores,
                    "per sample: residual from the final inliers in robust standard deviations")
      .def_readonly("trimmed_per_step", &RobustStart::Summary::trimmed_per_step)
      .def_readonly("fits", &RobustStart::Summary::fits)
      .def_readonly("seconds", &RobustStart::Summary::seconds)
      .def("brief_report", &RobustStart::Summary::BriefReport)
      .def("__repr__", &RobustStart::Summary::BriefReport);
  py::class_<Summary>(m, "Summary", "What LeveragedGP.fit did.")
      .def_readonly("success", &Summary::success)
      .def_readonly("message", &Summary::message)
      .def_readonly("solver", &Summary::solver)
      .def_property_readonly("start",
                             [](const Summary& s) { return std::string(ToString(s.start)); })
      .def_readonly("alternations", &Summary::alternations)
      .def_readonly("seconds", &Summary::seconds)
      .def_readonly("final_objective", &Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood", &Summary::final_log_marginal_likelihood)
      .def_readonly("sparsity", &Summary::sparsity)
      .def_readonly("jitter", &Summary::jitter)
      .def_readonly("proximal", &Summary::optimizer)
      .def_readonly("binary", &Summary::binary)
      .def_readonly("hyperparameters", &Summary::hyperparameters)
      .def_readonly("robust", &Summary::robust)
      .def("brief_report", &Summary::BriefReport)
      .def("full_report", &Summary::FullReport)
      .def("__repr__", &Summary::BriefReport);

  // LeveragedGP
  // -------------------------------------------------------------------------------------
  py::class_<LeveragedGP>(
      m, "LeveragedGP",
      "The leveraged GP: fit leverages (and optionally hyperparameters), then "
      "predict. LeveragedGP(kernel, options=None, **kwargs); kwargs as Options.")
      .def(py::init([](const Kernel& kernel, const std::optional<Options>& options,
                       const py::kwargs& kwargs) {
             Options o = options ? *options : Options();
             ApplyOptionKeywords(&o, kwargs);
             return std::make_unique<LeveragedGP>(kernel, o);
           }),
           py::arg("kernel"), py::arg("options") = py::none())
      .def("fit", &Fit, py::arg("inputs"), py::arg("outputs"),
           py::arg("initial_leverage") = py::none(),
           "Robust fit on inputs (n, d) and outputs (n, m) or (n,). Keyword arguments update the "
           "options first. Returns a Summary; raises ValueError (bad input) or RuntimeError.")
      .def("condition", &Condition, py::arg("inputs"), py::arg("outputs"), py::arg("leverage"),
           "No optimisation: condition on the data with the given leverages (in [-1, 1]).")
      .def("predict", &Predict, py::arg("test_inputs"),
           "(mean (n*, m), variance (n*, m), noisy_variance (n*, m)) at test leverage 1, each "
           "column in its output's units.")
      .def(
          "predict_covariance",
          [](const LeveragedGP& model, const Eigen::MatrixXd& test_inputs) {
            Eigen::MatrixXd covariance;
            std::string error;
            bool ok;
            {
              py::gil_scoped_release release;
              ok = model.PredictCovariance(test_inputs, &covariance, &error);
            }
            if (!ok) throw py::value_error(error);
            return covariance;
          },
          py::arg("test_inputs"),
          "Joint latent predictive covariance (n*, n*) at test leverage 1 in the first "
          "output's units (output j's is it times output_scale[j]**2; dense and CHOLMOD "
          "models; its diagonal is predict's first variance column).")
      .def("save", &Save, py::arg("path"), py::arg("input_columns") = py::none(),
           py::arg("output_columns") = py::none(), py::arg("description") = "",
           "Writes the model file (JSON, format_version 1), atomically.")
      .def_static(
          "load", [](const std::string& path) { return std::move(Load(path).first); },
          py::arg("path"), "Reads a model file; predictions equal the saved model's bit for bit.")
      // Copies: a view would change (or dangle) when the model is fitted again.
      .def_property_readonly("kernel", [](const LeveragedGP& g) { return Kernel(g.kernel()); })
      .def_property_readonly("options", [](const LeveragedGP& g) { return Options(g.options()); })
      .def_property_readonly("leverage",
                             [](const LeveragedGP& g) { return Eigen::VectorXd(g.leverage()); })
      .def_property_readonly("inputs",
                             [](const LeveragedGP& g) { return Eigen::MatrixXd(g.inputs()); })
      .def_property_readonly("outputs",
                             [](const LeveragedGP& g) { return Eigen::MatrixXd(g.outputs()); })
      .def_property_readonly(
          "output_offset",
          [](const LeveragedGP& g) { return Eigen::RowVectorXd(g.output_offset()); })
      .def_property_readonly(
          "output_scale", [](const LeveragedGP& g) { return Eigen::RowVectorXd(g.output_scale()); },
          "Per-output scale over the first output's (Options.output_scale).")
      .def_property_readonly("is_conditioned", &LeveragedGP::is_conditioned);

  m.def("save_model", &Save, py::arg("model"), py::arg("path"),
        py::arg("input_columns") = py::none(), py::arg("output_columns") = py::none(),
        py::arg("description") = "", "Same as LeveragedGP.save.");
  m.def(
      "load_model",
      [](const std::string& path) {
        auto loaded = Load(path);
        return py::make_tuple(py::cast(std::move(loaded.first)), MetadataDict(loaded.second));
      },
      py::arg("path"), "(model, metadata dict with input_columns, output_columns, description).");

  // MarginalLikelihood
  // ------------------------------------------------------------------------------
  py::class_<LikelihoodEvaluation>(m, "LikelihoodEvaluation")
      .def_readonly("log_marginal_likelihood", &LikelihoodEvaluation::log_marginal_likelihood)
      .def_readonly("leverage_gradient", &LikelihoodEvaluation::leverage_gradient,
                    "dL/dg_i (Eq. 8).")
      .def_readonly("leverage_gradient_stderr", &LikelihoodEvaluation::leverage_gradient_stderr)
      .def_readonly("log_hyper_gradient", &LikelihoodEvaluation::log_hyper_gradient,
                    "dL/dlog(theta), order of Kernel.hyperparameter_names.")
      .def_readonly("log_hyper_gradient_stderr", &LikelihoodEvaluation::log_hyper_gradient_stderr)
      .def_readonly("jitter", &LikelihoodEvaluation::jitter);
  py::class_<MarginalLikelihood>(m, "MarginalLikelihood",
                                 "The log marginal likelihood of the leveraged GP (Eq. 4) and its "
                                 "gradients in the leverages (Eq. 8) and log hyperparameters.")
      .def(py::init(&MakeLikelihood), py::arg("inputs"), py::arg("outputs"), py::arg("kernel"),
           py::arg("modulation") = "smooth", py::arg("solver") = "auto",
           py::arg("gradient") = "exact", py::arg("probes") = 64, py::arg("seed") = 1,
           py::arg("threads") = 0, py::arg("dense_below") = 1500)
      .def(
          "evaluate", &Evaluate, py::arg("leverage") = py::none(),
          py::arg("leverage_gradient") = true, py::arg("hyper_gradient") = true,
          "L at the leverages (default all ones) with the requested gradients; RuntimeError when K "
          "cannot be factorised even with jitter.")
      .def(
          "set_kernel",
          [](MarginalLikelihood& l, const Kernel& k) {
            CheckKernel(k, static_cast<int>(l.kernel_matrix().inputs().cols()));
            if (k.type() != l.kernel().type()) {
              throw py::value_error("set_kernel cannot change the kernel type");
            }
            l.SetKernel(k);
          },
          py::arg("kernel"))
      .def_property_readonly("kernel",
                             [](const MarginalLikelihood& l) { return Kernel(l.kernel()); })
      .def_property_readonly("is_sparse", &MarginalLikelihood::is_sparse)
      .def_property_readonly(
          "solver", [](const MarginalLikelihood& l) { return std::string(l.solver_name()); })
      .def_property_readonly("num_samples", &MarginalLikelihood::num_samples)
      .def_property_readonly("num_outputs", &MarginalLikelihood::num_outputs);

  // Data files
  // --------------------------------------------------------------------------------------
  m.def(
      "read_csv",
      [](const std::string& path) {
        Table table;
        std::string error;
        if (!ReadCsv(path, &table, &error)) throw py::value_error(error);
        return py::make_tuple(table.columns, py::cast(std::move(table.values)));
      },
      py::arg("path"), "(column names, values (rows, columns)) of a strict numeric CSV file.");
  m.def(
      "write_csv",
      [](const std::string& path, const std::vector<std::string>& columns,
         const Eigen::MatrixXd& values) {
        if (static_cast<Eigen::Index>(columns.size()) != values.cols()) {
          throw py::value_error(std::to_string(columns.size()) + " column names for " +
                                std::to_string(values.cols()) + " columns");
        }
        std::string error;
        if (!WriteCsv(path, columns, values, &error)) throw py::value_error(error);
      },
      py::arg("path"), py::arg("columns"), py::arg("values"),
      "Writes a CSV that reads back bit for bit, atomically.");

  // Experiments
  // -------------------------------------------------------------------------------------
  py::class_<FieldOptions>(m, "FieldOptions",
                           "Synthetic sensory field with outliers (the paper's Fig. 4-5 set-up).")
      .def(py::init(&MakeFieldOptions))
      .def_readwrite("sensors", &FieldOptions::sensors)
      .def_readwrite("outlier_rate", &FieldOptions::outlier_rate)
      .def_readwrite("signal_variance", &FieldOptions::signal_variance)
      .def_readwrite("length_scale", &FieldOptions::length_scale)
      .def_readwrite("noise_sd", &FieldOptions::noise_sd)
      .def_readwrite("grid", &FieldOptions::grid)
      .def_readwrite("features", &FieldOptions::features)
      .def_readwrite("seed", &FieldOptions::seed);
  py::class_<FieldProblem>(m, "FieldProblem")
      .def_readonly("inputs", &FieldProblem::inputs, "(n, 2) sensor locations.")
      .def_readonly("outputs", &FieldProblem::outputs, "(n, 1) readings.")
      .def_property_readonly("is_outlier",
                             [](const FieldProblem& p) {
                               py::array_t<bool> a(static_cast<py::ssize_t>(p.is_outlier.size()));
                               auto r = a.mutable_unchecked<1>();
                               for (size_t i = 0; i < p.is_outlier.size(); ++i)
                                 r(static_cast<py::ssize_t>(i)) = p.is_outlier[i];
                               return a;
                             })
      .def_readonly("grid_inputs", &FieldProblem::grid_inputs, "(grid^2, 2) lattice points.")
      .def_readonly("grid_truth", &FieldProblem::grid_truth, "Reference field on the lattice.");
  m.def(
      "make_field_problem",
      [](const std::optional<FieldOptions>& options, const py::kwargs& kwargs) {
        FieldOptions o = options ? *options : FieldOptions();
        ApplyKeywords(&o, kwargs, "FieldOptions");
        if (o.sensors < 1) throw py::value_error("sensors must be >= 1");
        if (o.grid < 1) throw py::value_error("grid must be >= 1");
        if (o.features < 1) throw py::value_error("features must be >= 1");
        if (!(o.outlier_rate >= 0.0 && o.outlier_rate <= 1.0)) {
          throw py::value_error("outlier_rate must lie in [0, 1]");
        }
        py::gil_scoped_release release;
        return MakeFieldProblem(o);
      },
      py::arg("options") = py::none(),
      "A deterministic field problem; keyword arguments as FieldOptions.");
  py::class_<RandomField>(m, "RandomField", "A GP sample path by random Fourier features.")
      .def(py::init<int, double, double, int, std::uint64_t>(), py::arg("dim"),
           py::arg("signal_variance"), py::arg("length_scale"), py::arg("features"),
           py::arg("seed"))
      .def(
          "evaluate",
          [](const RandomField& f, const Eigen::MatrixXd& points) { return f.Evaluate(points); },
          py::arg("points"));
  m.def(
      "rmse",
      [](const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
        if (a.size() != b.size()) throw py::value_error("vectors of different lengths");
        return Rmse(a, b);
      },
      py::arg("a"), py::arg("b"));
  m.def(
      "detection_scores",
      [](const Eigen::VectorXd& leverage, const std::vector<bool>& is_outlier, double threshold) {
        if (static_cast<size_t>(leverage.size()) != is_outlier.size()) {
          throw py::value_error("need one outlier flag per leverage");
        }
        double recall = 0.0, precision = 0.0;
        DetectionScores(leverage, is_outlier, threshold, &recall, &precision);
        return py::make_tuple(recall, precision);
      },
      py::arg("leverage"), py::arg("is_outlier"), py::arg("threshold") = 0.5,
      "(recall, precision) of flagged samples (leverage < threshold) against the true outliers.");

  // The experiments' methods and the field experiment (the navigation one is the CLI's).
  m.def("learner_names", &LearnerNames, "Every method name make_learner knows.");
  py::class_<Learner>(m, "Learner", "One of the experiments' methods (see learner_names()).")
      .def_property_readonly("name", &Learner::name)
      .def(
          "fit",
          [](Learner& learner, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
             const std::vector<int>& groups) {
            std::string error;
            bool ok;
            {
              py::gil_scoped_release release;
              ok = learner.Fit(inputs, outputs, groups, &error);
            }
            if (!ok) throw py::value_error(error);
          },
          py::arg("inputs"), py::arg("outputs"), py::arg("groups") = std::vector<int>())
      .def(
          "predict",
          [](const Learner& learner, const Eigen::MatrixXd& test_inputs) {
            Eigen::MatrixXd mean;
            std::string error;
            bool ok;
            {
              py::gil_scoped_release release;
              ok = learner.Predict(test_inputs, &mean, &error);
            }
            if (!ok) throw py::value_error(error);
            return mean;
          },
          py::arg("test_inputs"))
      .def_property_readonly("leverage", &Learner::leverage);
  m.def(
      "make_learner",
      [](const std::string& name, bool fit_hyperparameters, double lambda_, std::uint64_t seed,
         bool ard, int threads, const std::string& kernel) {
        LearnerOptions options;
        if (!FromString(kernel, &options.kernel))
          throw py::value_error("unknown kernel type '" + kernel + "' (se, wendland, matern)");
        options.fit_hyperparameters = fit_hyperparameters;
        options.lambda = lambda_;
        options.seed = seed;
        options.ard = ard;
        if (threads < 1) throw py::value_error("threads must be >= 1");
        options.threads = threads;
        std::string error;
        std::unique_ptr<Learner> learner = MakeLearner(name, options, &error);
        if (!learner) throw py::value_error(error);
        return learner;
      },
      py::arg("name"), py::arg("fit_hyperparameters") = true, py::arg("lambda_") = 0.0,
      py::arg("seed") = 1, py::arg("ard") = false, py::arg("threads") = 1, py::arg("kernel") = "se",
      "A method of the experiments by name; kernel: 'se', 'wendland' or 'matern' (start from "
      "InitialKernel); ard: one length scale per input.");
  m.def(
      "run_field_experiment",
      [](int runs, const std::vector<double>& outlier_rates, int sensors,
         const std::vector<std::string>& methods, std::uint64_t seed, int threads,
         const std::string& out_dir) {
        FieldExperimentOptions options;
        options.runs = runs;
        options.outlier_rates = outlier_rates;
        options.sensors = sensors;
        options.methods = methods;
        options.seed = seed;
        options.threads = threads;
        options.out_dir = out_dir;
        options.progress = false;
        FieldExperimentResult result;
        std::string error;
        bool ok;
        {
          py::gil_scoped_release release;
          ok = RunFieldExperiment(options, &result, &error);
        }
        if (!ok) throw py::value_error(error);
        return SummaryDicts(result.summary, {"rmse", "sparsity", "recall", "precision", "seconds"});
      },
      py::arg("runs") = 5, py::arg("outlier_rates") = std::vector<double>{0.0, 0.1, 0.2},
      py::arg("sensors") = 200, py::arg("methods") = std::vector<std::string>(),
      py::arg("seed") = 1, py::arg("threads") = 0, py::arg("out_dir") = std::string(),
      "The sensory-field experiment (docs/experiments.md); returns the summary rows.");
  DefineNavigation(m);
}

}  // namespace python
}  // namespace levgp

// The extension is levgp._levgp; the package's __init__.py re-exports it as `levgp`.
PYBIND11_MODULE(_levgp, m) { levgp::python::DefineModule(m); }
