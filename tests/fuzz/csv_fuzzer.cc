// libFuzzer target: the CSV reader (ParseCsv is ReadCsv on bytes in memory). Any input must give
// true with a consistent table, or false with a located message; never a crash or a hang. The
// reader of a file's parts (csv_parts.h, each MPI rank's) must agree with it on every input: the
// same verdict, the same rows, the same message.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "levgp/io/csv_parts.h"
#include "levgp/io/dataset_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  static const std::string path = "/tmp/levgp_fuzz_parts_" + std::to_string(::getpid()) + ".csv";
  levgp::Table table;
  std::string error;
  const bool whole = levgp::ParseCsv(text, path, &table, &error);
  if (whole) {
    if (table.columns.empty() || table.values.cols() != static_cast<long>(table.columns.size()) ||
        table.num_rows() == 0 || !table.values.allFinite())
      std::abort();
    // Whatever was read selects and writes back.
    Eigen::MatrixXd selected;
    if (!levgp::SelectColumns(table, {table.columns.front()}, &selected, &error)) std::abort();
  } else if (error.rfind(path + ":", 0) != 0) {
    std::abort();  // every error names the place
  }
  FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) return 0;
  const bool written = std::fwrite(text.data(), 1, text.size(), file) == text.size();
  if (std::fclose(file) != 0 || !written) return 0;
  const int parts = 1 + static_cast<int>(size % 7);
  Eigen::MatrixXd values;
  std::string part_error;
  const bool in_parts = levgp::ReadCsvInParts(path, parts, &values, &part_error);
  std::remove(path.c_str());
  if (in_parts != whole) std::abort();
  if (whole && values != table.values) std::abort();
  if (!whole && part_error != error) std::abort();
  return 0;
}
