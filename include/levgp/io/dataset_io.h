// Numeric CSV tables in and out: the data format of the CLI.
//
// Reading is strict, because a silently misread column is worse than a refused file: every field
// must be a complete finite number, every row must have as many fields as the header, and each
// error names its place as `FILE:LINE:COLUMN: message`, with LINE the 1-based line of the file and
// COLUMN the 1-based field number within that line (not a character offset).
//
// Writing is atomic: the content goes to a temporary file in the target's directory, is flushed to
// disk and renamed over the target, so a reader never sees a half-written file.
#ifndef LEVGP_IO_DATASET_IO_H_
#define LEVGP_IO_DATASET_IO_H_

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// A numeric table with named columns.
struct LEVGP_EXPORT Table {
  /// The file the table was read from (used to name it in error messages).
  std::string path;
  /// Column names, in file order, unique.
  std::vector<std::string> columns;
  /// rows x columns.size(). Data row r came from line r + 2 of the file (line 1 is the header;
  /// blank lines are only accepted at the end of the file, so the mapping is exact).
  Eigen::MatrixXd values;

  int num_rows() const { return static_cast<int>(values.rows()); }
  /// Index of `name` in columns, or -1.
  int ColumnIndex(const std::string& name) const;
};

/// Reads a comma-separated file with a header row into *table.
///
/// - The first line names the columns; names may be wrapped in double quotes (as R's write.csv
/// does)
///   and are trimmed of surrounding spaces. Names must be non-empty and unique. A first line made
///   only of numbers is reported as a missing header.
/// - Every further line holds one number per column, parsed strictly: the whole field (spaces
/// around it
///   aside) must be a decimal number; "NA", "nan", "inf" and friends are rejected.
/// - Line endings "\n" or "\r\n"; a UTF-8 byte-order mark is skipped; blank lines at the end are
///   ignored, blank lines elsewhere are errors.
///
/// Errors (in *error, as `FILE:LINE:COLUMN: message`): unreadable file, empty file, missing header,
/// empty or duplicate column name, ragged row (wrong number of fields), non-number, non-finite
/// value, no data rows. On failure *table is left unspecified.
LEVGP_EXPORT bool ReadCsv(const std::string& path, Table* table, std::string* error);

/// ReadCsv on text already in memory: `content` is the whole file, `path` only names it in error
/// messages and in table->path. Same rules and errors as ReadCsv (the fuzzing entry point).
LEVGP_EXPORT bool ParseCsv(const std::string& content, const std::string& path, Table* table,
                           std::string* error);

/// Copies the named columns of `table`, in the order given, into *out (rows x names.size()). A name
/// may appear more than once. Error: "FILE: no column 'x3' (columns: a, b, c)".
LEVGP_EXPORT bool SelectColumns(const Table& table, const std::vector<std::string>& names,
                                Eigen::MatrixXd* out, std::string* error);

/// True when every value of the leverage column `name` lies in [-1, 1]; else false with the first
/// one outside, "FILE:LINE:COLUMN: leverage 1.5 in column 'g' is outside [-1, 1]", the table's
/// rows being the file's lines from `first_line` (2 for a whole file). A missing column gives
/// SelectColumns' message.
LEVGP_EXPORT bool CheckLeverageRange(const Table& table, const std::string& name,
                                     long long first_line, std::string* error);

/// Splits "x1, x2,x3" at commas into {"x1", "x2", "x3"}, trimming spaces. Empty items are kept (as
/// "") so that the caller can reject "x1,,x2" by name; an empty text gives an empty list.
LEVGP_EXPORT std::vector<std::string> SplitList(const std::string& text);

/// Writes `content` to `path` atomically: a temporary file `path.tmp.PID.COUNTER` in the same
/// directory is written, flushed, fsync'ed and renamed over `path`. On any failure the temporary
/// file is removed, `path` is untouched, and *error says what failed (with the system's reason).
LEVGP_EXPORT bool WriteFileAtomically(const std::string& path, const std::string& content,
                                      std::string* error);

/// Writes a header row and one line per matrix row, numbers with 17 significant digits (so reading
/// the file back gives the same doubles bit for bit), atomically. Names containing a comma, a quote
/// or surrounding spaces are written in double quotes. Requires columns.size() == values.cols() and
/// finite values.
LEVGP_EXPORT bool WriteCsv(const std::string& path, const std::vector<std::string>& columns,
                           const Eigen::MatrixXd& values, std::string* error);

/// The text of one number as WriteCsv writes it (17 significant digits, "%.17g").
LEVGP_EXPORT std::string FormatDouble(double value);

/// ReadCsv a chunk of rows at a time, so that memory holds one chunk and not the file (levgp
/// predict on 10^6 test points). The rules and messages are ReadCsv's, line numbers those of the
/// whole file; a blank line is an error only once a data line follows it.
class LEVGP_EXPORT CsvChunkReader {
 public:
  CsvChunkReader();
  ~CsvChunkReader();
  CsvChunkReader(const CsvChunkReader&) = delete;
  CsvChunkReader& operator=(const CsvChunkReader&) = delete;

  /// Opens the file and reads its header; fails as ReadCsv does on an unreadable file, a missing
  /// or bad header, or a file without data rows.
  bool Open(const std::string& path, std::string* error);
  /// The next rows, at most max_rows of them, into *table (path and columns set, values
  /// rows x columns); zero rows at the end of the file. False with *error on a bad row.
  bool Next(int max_rows, Table* table, std::string* error);
  /// Rows returned so far (the next chunk's first row is line rows_read() + 2 of the file).
  long long rows_read() const { return rows_read_; }

 private:
  struct Stream;
  std::unique_ptr<Stream> stream_;
  std::string path_;
  std::vector<std::string> columns_;
  long long rows_read_ = 0;
  long long line_number_ = 1;  ///< Of the last line read.
  long long first_blank_ = 0;  ///< Line of a pending blank line (0: none).
  bool buffered_ = false;      ///< The first data line, read by Open to check it exists.
  std::string buffered_line_;
};

/// WriteCsv in pieces: the header at Open, rows at every Append, all of it in a temporary file
/// `path.tmp.PID.COUNTER` beside `path` until Commit fsyncs it and renames it over `path` (as
/// WriteFileAtomically). Abort, or destruction before Commit, removes the temporary file, so an
/// interrupted or failed writer leaves `path` as it was. Same format as WriteCsv.
/// A file written piece by piece and published whole: Open creates a temporary file beside `path`
/// (as WriteFileAtomically names it), Write appends, Commit flushes, fsyncs and renames it over
/// `path`; Abort (or the destructor, or any failure) removes it and leaves `path` untouched.
class LEVGP_EXPORT AtomicFileWriter {
 public:
  AtomicFileWriter() = default;
  ~AtomicFileWriter();
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  bool Open(const std::string& path, std::string* error);
  bool Write(const std::string& text, std::string* error);
  bool Commit(std::string* error);
  void Abort();
  bool is_open() const { return fd_ >= 0; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::string temp_;
  int fd_ = -1;
};

class LEVGP_EXPORT CsvWriter {
 public:
  bool Open(const std::string& path, const std::vector<std::string>& columns, std::string* error);
  /// Rows with one value per column, all finite (the error names the row of the whole file).
  bool Append(const Eigen::MatrixXd& values, std::string* error);
  bool Commit(std::string* error);
  void Abort() { file_.Abort(); }

 private:
  AtomicFileWriter file_;
  std::vector<std::string> columns_;
  long long rows_ = 0;
};

}  // namespace levgp

#endif  // LEVGP_IO_DATASET_IO_H_
