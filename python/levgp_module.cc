// The levgp Python module: the public C++ API (include/levgp/) with numpy arrays in and out. The
// bindings live in bindings/, one file per concept; bindings/bindings.h states their conventions.
#include <pybind11/pybind11.h>

#include "bindings/bindings.h"
#include "levgp/levgp.h"

// The extension is levgp._levgp; the package's __init__.py re-exports it as `levgp`.
PYBIND11_MODULE(_levgp, m) {
  m.doc() =
      "Leveraged Gaussian processes (Choi, Lee and Oh, ICRA 2016): robust regression in which "
      "every training sample carries a leverage in [0, 1] that modulates the kernel (Eq. 2).";
  m.attr("__version__") = levgp::Version();
  m.def("version", &levgp::Version, "The version of the linked levgp library.");
  m.attr("MODEL_FORMAT") = levgp::kModelFormat;
  m.attr("MODEL_FORMAT_VERSION") = levgp::kModelFormatVersion;
  levgp::python::DefineKernel(m);
  levgp::python::DefineOptions(m);
  levgp::python::DefineSummaries(m);
  levgp::python::DefineModel(m);
  levgp::python::DefineLikelihood(m);
  levgp::python::DefineCsv(m);
  levgp::python::DefineField(m);
  levgp::python::DefineExperiments(m);
  levgp::python::DefineNavigation(m);
}
