// The bindings of the levgp Python module, one function per concept; levgp_module.cc calls them.
//
// Conventions, the same everywhere:
// - Enumerations are strings, spelled as on the command line ("se", "wendland", "binary", "l1",
//   ...).
// - Matrices arrive as numpy arrays (any order, any float dtype; a 1-D array is one column) and are
//   converted once into the Eigen matrix the C++ API takes. Results are moved into numpy arrays
//   that own the C++ memory (no copy); properties of a model return copies (a view would dangle
//   when the model is fitted again).
// - The C++ functions report failure with a message; here the message becomes the exception text:
//   ValueError for bad input (options, shapes, hyperparameters, files), RuntimeError for numerical
//   failure (a factorisation that fails even with jitter, a non-finite objective).
// - Fit, Predict, Evaluate, model loading and field generation release the GIL.
#ifndef LEVGP_PYTHON_BINDINGS_BINDINGS_H_
#define LEVGP_PYTHON_BINDINGS_BINDINGS_H_

#include <pybind11/pybind11.h>

namespace levgp {
namespace python {

// pybind11 writes a function's signature into its docstring when the function is defined, naming
// only the classes registered by then, and needs a class registered before an instance of it is a
// default argument. So the order of these calls is part of the module's behaviour: the order below
// is the one PYBIND11_MODULE keeps.

void DefineKernel(pybind11::module_& m);
void DefineOptions(pybind11::module_& m);
void DefineSummaries(pybind11::module_& m);
void DefineModel(pybind11::module_& m);
void DefineLikelihood(pybind11::module_& m);
void DefineCsv(pybind11::module_& m);
void DefineField(pybind11::module_& m);
void DefineExperiments(pybind11::module_& m);
void DefineNavigation(pybind11::module_& m);

}  // namespace python
}  // namespace levgp

#endif  // LEVGP_PYTHON_BINDINGS_BINDINGS_H_
