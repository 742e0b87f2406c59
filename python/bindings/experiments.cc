#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {

void DefineExperiments(py::module_& m) {
  m.def("learner_names", &LearnerNames, "Every method name make_learner knows.");
  py::class_<Learner>(m, "Learner", "One of the experiments' methods (see learner_names()).")
      .def_property_readonly("name", &Learner::name)
      .def(
          "fit",
          [](Learner& learner, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
             const std::vector<int>& groups) {
            CallWithoutGil(
                [&](std::string* error) { return learner.Fit(inputs, outputs, groups, error); });
          },
          py::arg("inputs"), py::arg("outputs"), py::arg("groups") = std::vector<int>())
      .def(
          "predict",
          [](const Learner& learner, const Eigen::MatrixXd& test_inputs) {
            Eigen::MatrixXd mean;
            CallWithoutGil(
                [&](std::string* error) { return learner.Predict(test_inputs, &mean, error); });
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
        CallWithoutGil(
            [&](std::string* error) { return RunFieldExperiment(options, &result, error); });
        return SummaryDicts(result.summary, {"rmse", "sparsity", "recall", "precision", "seconds"});
      },
      py::arg("runs") = 5, py::arg("outlier_rates") = std::vector<double>{0.0, 0.1, 0.2},
      py::arg("sensors") = 200, py::arg("methods") = std::vector<std::string>(),
      py::arg("seed") = 1, py::arg("threads") = 0, py::arg("out_dir") = std::string(),
      "The sensory-field experiment (docs/experiments.md); returns the summary rows.");
}

}  // namespace python
}  // namespace levgp
