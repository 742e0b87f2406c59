#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

using Options = LeveragedGP::Options;
using Summary = LeveragedGP::Summary;

// True when Fit/Condition would refuse these arguments before any numerical work (LeveragedGP's
// Prepare and Condition checks); a failure after that is numerical.
bool InputsAcceptable(const LeveragedGP& model, const Eigen::MatrixXd& inputs,
                      const Eigen::MatrixXd& outputs, const std::vector<int>& groups = {}) {
  if (inputs.rows() == 0 || inputs.cols() == 0 || outputs.cols() == 0) return false;
  if (inputs.rows() != outputs.rows()) return false;
  if (!AllFinite(inputs) || !AllFinite(outputs)) return false;
  if (!model.kernel().IsValid(static_cast<int>(inputs.cols()), nullptr)) return false;
  if (!model.options().IsValid(nullptr)) return false;
  if (!CheckGroups(groups, static_cast<int>(inputs.rows()), nullptr)) return false;
  return true;
}

// The message is the C++ library's; only the exception type is decided here.
[[noreturn]] void Throw(bool bad_input, const std::string& message) {
  if (bad_input) throw py::value_error(message);
  throw std::runtime_error(message);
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

Summary Fit(LeveragedGP* model, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
            const std::optional<Eigen::VectorXd>& initial_leverage,
            const std::optional<std::vector<int>>& groups, const py::kwargs& kwargs) {
  if (kwargs.size() > 0) {
    Options options = model->options();
    ApplyOptionKeywords(&options, kwargs);
    *model = LeveragedGP(model->kernel(), options);
  }
  if (model->options().search.start == StartRule::kGiven && !initial_leverage) {
    throw py::value_error("start 'given' needs initial_leverage (the starting leverages)");
  }
  const std::vector<int> ids = groups ? *groups : std::vector<int>();
  const bool acceptable = InputsAcceptable(*model, inputs, outputs, ids);
  Summary summary;
  bool ok;
  {
    py::gil_scoped_release release;
    ok = model->Fit(inputs, outputs, &summary,
                    initial_leverage ? *initial_leverage : Eigen::VectorXd(), ids);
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
  // Predict has no numerical failure mode: it solves with the factor of the last fit.
  CallWithoutGil(
      [&](std::string* error) { return model.Predict(test_inputs, &prediction, error); });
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
  CallWithoutGil([&](std::string* error) { return SaveModel(model, meta, path, error); });
}

std::pair<std::unique_ptr<LeveragedGP>, ModelMetadata> Load(const std::string& path) {
  std::unique_ptr<LeveragedGP> model;
  ModelMetadata meta;
  CallWithoutGil([&](std::string* error) { return LoadModel(path, &model, &meta, error); });
  return {std::move(model), std::move(meta)};
}

}  // namespace

void DefineModel(py::module_& m) {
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
           py::arg("initial_leverage") = py::none(), py::arg("groups") = py::none(),
           "Robust fit on inputs (n, d) and outputs (n, m) or (n,); groups: one id (>= 0) per "
           "sample, the samples of a group sharing one leverage (tied demonstrations). Keyword "
           "arguments update the options first. Returns a Summary; raises ValueError (bad input) "
           "or RuntimeError.")
      .def("condition", &Condition, py::arg("inputs"), py::arg("outputs"), py::arg("leverage"),
           "No optimisation: condition on the data with the given leverages (in [-1, 1]).")
      .def("predict", &Predict, py::arg("test_inputs"),
           "(mean (n*, m), variance (n*, m), noisy_variance (n*, m)) at test leverage 1, each "
           "column in its output's units.")
      .def(
          "predict_covariance",
          [](const LeveragedGP& model, const Eigen::MatrixXd& test_inputs) {
            Eigen::MatrixXd covariance;
            CallWithoutGil([&](std::string* error) {
              return model.PredictCovariance(test_inputs, &covariance, error);
            });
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
}

}  // namespace python
}  // namespace levgp
