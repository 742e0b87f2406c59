// libFuzzer target: the CSV reader (ParseCsv is ReadCsv on bytes in memory). Any input must give
// true with a consistent table, or false with a located message; never a crash or a hang.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "levgp/io/dataset_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  levgp::Table table;
  std::string error;
  if (levgp::ParseCsv(text, "fuzz.csv", &table, &error)) {
    if (table.columns.empty() || table.values.cols() != static_cast<long>(table.columns.size()) ||
        table.num_rows() == 0 || !table.values.allFinite())
      std::abort();
    // Whatever was read selects and writes back.
    Eigen::MatrixXd selected;
    if (!levgp::SelectColumns(table, {table.columns.front()}, &selected, &error)) std::abort();
  } else if (error.rfind("fuzz.csv:", 0) != 0) {
    std::abort();  // every error names the place
  }
  return 0;
}
