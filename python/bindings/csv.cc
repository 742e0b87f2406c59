#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <utility>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {

void DefineCsv(py::module_& m) {
  m.def(
      "read_csv",
      [](const std::string& path) {
        Table table;
        std::string error;
        if (!ReadCsv(path, &table, &error)) throw py::value_error(error);
        return py::make_tuple(table.columns, py::cast(std::move(table.values)));
      },
      py::arg("path"), "(column names, values (rows, columns)) of a strict numeric CSV file.");
  m.def(
      "write_csv",
      [](const std::string& path, const std::vector<std::string>& columns,
         const Eigen::MatrixXd& values) {
        if (static_cast<Eigen::Index>(columns.size()) != values.cols()) {
          throw py::value_error(std::to_string(columns.size()) + " column names for " +
                                std::to_string(values.cols()) + " columns");
        }
        std::string error;
        if (!WriteCsv(path, columns, values, &error)) throw py::value_error(error);
      },
      py::arg("path"), py::arg("columns"), py::arg("values"),
      "Writes a CSV that reads back bit for bit, atomically.");
}

}  // namespace python
}  // namespace levgp
