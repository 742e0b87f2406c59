#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <string>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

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

}  // namespace

void DefineKernel(py::module_& m) {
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
            int smoothness;
            ParseKernelName(type, &kernel_type, &smoothness);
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
}

}  // namespace python
}  // namespace levgp
