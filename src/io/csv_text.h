// The strict CSV rules of dataset_io.h, shared by the whole-file reader (dataset_io.cc) and the
// reader of one part of a file (csv_parts.cc), so that both accept and refuse the same text with
// the same messages.
#ifndef LEVGP_SRC_IO_CSV_TEXT_H_
#define LEVGP_SRC_IO_CSV_TEXT_H_

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

namespace levgp {
namespace internal {
namespace csv {

/// "FILE:LINE:COLUMN: ", the start of every message.
std::string Place(const std::string& path, long long line, int column);
bool IsBlank(std::string_view line);
/// The header row (line 1): column names, non-empty and unique, not all numbers.
bool ParseHeader(std::string_view line, const std::string& path, std::vector<std::string>* columns,
                 std::string* error);
std::string BlankLineError(const std::string& path, long long line_number, size_t num_columns);
/// One data line (not blank) into row r of *values.
bool ParseRow(std::string_view line, long long line_number, const std::string& path,
              const std::vector<std::string>& columns, std::vector<std::string_view>* fields,
              Eigen::MatrixXd* values, Eigen::Index r, std::string* error);

}  // namespace csv
}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_IO_CSV_TEXT_H_
