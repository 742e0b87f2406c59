// One part of a CSV file, read on its own: the way each MPI rank reads its share of a data set that
// no rank should hold whole (docs/scale_out.md). The parts of a file are equal byte ranges; part p
// of P holds the lines that start in bytes [p size / P, (p + 1) size / P), so every line belongs to
// exactly one part whatever the line lengths. Reading the parts and merging their statuses
// (MergeCsvParts) accepts exactly the files ReadCsv accepts, with the same rows in the same order,
// and refuses the others with ReadCsv's message, FILE:LINE:COLUMN included.
//
// A part knows how many lines start in it before it knows where they are in the file, so reading
// takes two steps: Open (the header and the part's bytes; lines() counts them), then Parse with the
// file line of its first line, which is 2 plus the lines of the parts before it (a prefix sum).
#ifndef LEVGP_IO_CSV_PARTS_H_
#define LEVGP_IO_CSV_PARTS_H_

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// What one part found, for MergeCsvParts. Line numbers are the file's (1-based), 0 for none.
struct LEVGP_EXPORT CsvPartStatus {
  long long first_blank = 0;  ///< The part's first blank line.
  long long last_data = 0;    ///< Its last line that is not blank (a refused row counts).
  long long error_line = 0;   ///< Its first refused row; `error` then holds ReadCsv's message.
  std::string error;
};

class LEVGP_EXPORT CsvPartReader {
 public:
  /// Reads the header line and the bytes of part `part` of `parts`. False with ReadCsv's message
  /// for an unreadable file or a bad header; a blank first line is left to MergeCsvParts (it is a
  /// missing header only if the file holds data).
  bool Open(const std::string& path, int part, int parts, std::string* error);
  /// The header's column names (empty when the first line is blank).
  const std::vector<std::string>& columns() const { return columns_; }
  bool header_blank() const { return header_blank_; }
  /// Lines starting in this part, blank ones included, the header excluded.
  long long lines() const { return static_cast<long long>(line_starts_.size()); }
  /// Parses the part's lines, numbering them from first_line, into *values (rows x columns) and
  /// *status. Blank lines are skipped (whether one is an error depends on the parts after it);
  /// parsing stops at the first refused row. Call once, after Open.
  void Parse(long long first_line, Eigen::MatrixXd* values, CsvPartStatus* status);

 private:
  std::string path_;
  std::vector<std::string> columns_;
  bool header_blank_ = false;
  std::string text_;                 // the part's lines, the last one whole
  std::vector<size_t> line_starts_;  // offsets into text_
};

/// ReadCsv's verdict on the whole file from its parts' statuses in file order (and whether the
/// first line is blank, and the header's column count): true when the file is accepted, else
/// false with the message ReadCsv gives (the earliest error in the file: a blank line followed by
/// data, or a refused row; a file without data rows; a blank header).
LEVGP_EXPORT bool MergeCsvParts(const std::string& path, bool header_blank, size_t num_columns,
                                const std::vector<CsvPartStatus>& parts, std::string* error);

/// Reads the file in `parts` parts in this process, one after the other, and merges them: what
/// ReadCsvOnRanks does over MPI, here for tests and fuzzing (it must equal ReadCsv's values or
/// message). *values holds every column, rows in file order.
LEVGP_EXPORT bool ReadCsvInParts(const std::string& path, int parts, Eigen::MatrixXd* values,
                                 std::string* error);

}  // namespace levgp

#endif  // LEVGP_IO_CSV_PARTS_H_
