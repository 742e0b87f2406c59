#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

GradientMethod ParseGradient(const std::string& t) {
  return ParseEnum<GradientMethod>(t, "gradient method", "exact or stochastic");
}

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

void DefineLikelihood(py::module_& m) {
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
}

}  // namespace python
}  // namespace levgp
