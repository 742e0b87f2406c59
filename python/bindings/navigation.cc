#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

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

}  // namespace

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
        CallWithoutGil(
            [&](std::string* error) { return RunNavigationExperiment(options, &result, error); });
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

}  // namespace python
}  // namespace levgp
