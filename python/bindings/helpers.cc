#include "bindings/helpers.h"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

namespace py = pybind11;

namespace levgp {
namespace python {

Modulation ParseModulation(const std::string& t) {
  return ParseEnum<Modulation>(t, "modulation", "smooth or linear");
}
SolverType ParseSolver(const std::string& t) {
  return ParseEnum<SolverType>(t, "solver", "dense, cholmod, full-scale, vecchia or auto");
}

void ParseKernelName(const std::string& name, KernelType* type, int* smoothness) {
  *smoothness = 1;
  if (!KernelFromName(name, type, smoothness)) {
    throw py::value_error("unknown kernel '" + name +
                          "' (expected se, matern12, matern32, matern52 or wendland)");
  }
}

bool AllFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

void CheckKernel(const Kernel& kernel, int input_dim) {
  std::string error;
  if (!kernel.IsValid(input_dim, &error)) throw py::value_error(error);
}

void ApplyOptionKeywords(LeveragedGP::Options* options, const py::kwargs& kwargs) {
  // An option until 24 December 2026; the groups describe the data, so fit takes them.
  if (kwargs.contains("groups"))
    throw py::type_error(
        "groups is not an option: pass it to fit (LeveragedGP.fit(X, y, groups=...))");
  ApplyKeywords(options, kwargs, "Options");
  if (!kwargs.contains("method") && options->search.penalty.regularizer != Regularizer::kL1) {
    options->search.method = FitMethod::kProximal;
  }
  if (options->search.method == FitMethod::kBinary &&
      options->search.penalty.regularizer != Regularizer::kL1) {
    throw py::value_error(std::string("method binary needs regularizer l1 (got ") +
                          ToString(options->search.penalty.regularizer) + ")");
  }
}

py::array_t<bool> BoolArray(const std::vector<bool>& flags) {
  py::array_t<bool> a(static_cast<py::ssize_t>(flags.size()));
  auto r = a.mutable_unchecked<1>();
  for (size_t i = 0; i < flags.size(); ++i) r(static_cast<py::ssize_t>(i)) = flags[i];
  return a;
}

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

}  // namespace python
}  // namespace levgp
