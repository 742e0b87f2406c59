#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <optional>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

FieldOptions MakeFieldOptions(const py::kwargs& kwargs) {
  FieldOptions options;
  ApplyKeywords(&options, kwargs, "FieldOptions");
  return options;
}

}  // namespace

void DefineField(py::module_& m) {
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
                             [](const FieldProblem& p) { return BoolArray(p.is_outlier); })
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
}

}  // namespace python
}  // namespace levgp
