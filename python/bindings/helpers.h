// What several binding files share: enumerations parsed from strings, argument checks, keyword
// arguments applied as attributes, and conversions to Python objects.
#ifndef LEVGP_PYTHON_BINDINGS_HELPERS_H_
#define LEVGP_PYTHON_BINDINGS_HELPERS_H_

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <string>
#include <vector>

#include "levgp/levgp.h"

namespace levgp {
namespace python {

template <typename Enum>
Enum ParseEnum(const std::string& text, const char* what, const char* expected) {
  Enum value;
  if (!FromString(text, &value)) {
    throw pybind11::value_error(std::string("unknown ") + what + " '" + text + "' (expected " +
                                expected + ")");
  }
  return value;
}

Modulation ParseModulation(const std::string& t);
SolverType ParseSolver(const std::string& t);

// KernelFromName (smoothness 1 unless the name says otherwise); ValueError for an unknown name.
void ParseKernelName(const std::string& name, KernelType* type, int* smoothness);

bool AllFinite(const Eigen::MatrixXd& m);

// ValueError naming the first invalid hyperparameter.
void CheckKernel(const Kernel& kernel, int input_dim);

// Applies keyword arguments as attributes of a bound object (the properties do the parsing), so
// that Options(lambda_=3) and options.lambda_ = 3 are one code path. Unknown names are a TypeError,
// as for any Python call.
template <typename T>
void ApplyKeywords(T* target, const pybind11::kwargs& kwargs, const char* type_name) {
  pybind11::object self = pybind11::cast(target, pybind11::return_value_policy::reference);
  for (const auto& item : kwargs) {
    const std::string key = pybind11::cast<std::string>(item.first);
    if (!pybind11::hasattr(self, key.c_str()) || key.rfind("_", 0) == 0) {
      throw pybind11::type_error(std::string(type_name) + ": unknown option '" + key + "'");
    }
    pybind11::setattr(self, key.c_str(), item.second);
  }
}

// Options(**kwargs), with the command line's defaults for an unnamed method: a regulariser other
// than l1 needs PLM (the flip search optimises the l1 objective; it ties groups itself).
void ApplyOptionKeywords(LeveragedGP::Options* options, const pybind11::kwargs& kwargs);

// Runs `call` (bool(std::string* error)) with the GIL released, so that other Python threads run
// while the library works; a false return is a ValueError carrying the call's message.
template <typename Call>
void CallWithoutGil(const Call& call) {
  std::string error;
  bool ok;
  {
    pybind11::gil_scoped_release release;
    ok = call(&error);
  }
  if (!ok) throw pybind11::value_error(error);
}

pybind11::array_t<bool> BoolArray(const std::vector<bool>& flags);

// One dict per (method, rate) of an experiment's summary: the mean and the standard error
// ("<metric>_se") of each metric, named in the summary's order.
pybind11::list SummaryDicts(const std::vector<SummaryRow>& summary,
                            const std::vector<std::string>& metrics);

}  // namespace python
}  // namespace levgp

#endif  // LEVGP_PYTHON_BINDINGS_HELPERS_H_
