#include "levgp/io/dataset_io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string_view>
#include <system_error>
#include <unordered_map>

#include "csv_text.h"

namespace levgp {
namespace internal {
namespace csv {

std::string Place(const std::string& path, long long line, int column) {
  return path + ":" + std::to_string(line) + ":" + std::to_string(column) + ": ";
}

std::string_view Trim(std::string_view text) {
  size_t begin = 0;
  size_t end = text.size();
  while (begin < end && (text[begin] == ' ' || text[begin] == '\t')) ++begin;
  while (end > begin && (text[end - 1] == ' ' || text[end - 1] == '\t')) --end;
  return text.substr(begin, end - begin);
}

// Splits one line at commas that are not inside double quotes (a quoted header name may hold one).
// Quotes are kept in the fields: header names are unquoted by the caller, and a quoted data field
// is rejected as a non-number.
void SplitFields(std::string_view line, std::vector<std::string_view>* fields) {
  fields->clear();
  size_t start = 0;
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    if (line[i] == '"') {
      quoted = !quoted;
    } else if (line[i] == ',' && !quoted) {
      fields->push_back(line.substr(start, i - start));
      start = i + 1;
    }
  }
  fields->push_back(line.substr(start));
}

enum class ParseResult { kOk, kNotANumber, kNonFinite };

// Strict: the whole (trimmed) field must be consumed by the parse, and the value must be finite.
ParseResult ParseNumber(std::string_view field, double* value) {
  field = Trim(field);
  if (field.empty()) return ParseResult::kNotANumber;
  std::string_view digits = field;
  // from_chars rejects a leading '+', which other programs write.
  if (digits.size() > 1 && digits[0] == '+' && digits[1] != '-' && digits[1] != '+') {
    digits.remove_prefix(1);
  }
  const char* begin = digits.data();
  const char* end = begin + digits.size();
  const auto [ptr, ec] = std::from_chars(begin, end, *value, std::chars_format::general);
  if (ptr != end) return ParseResult::kNotANumber;
  if (ec == std::errc::result_out_of_range) {
    // Overflow is a non-finite value; underflow (a subnormal or zero) is an ordinary number, which
    // strtod rounds correctly.
    const std::string copy(digits);
    *value = std::strtod(copy.c_str(), nullptr);
    return std::isfinite(*value) ? ParseResult::kOk : ParseResult::kNonFinite;
  }
  if (ec != std::errc()) return ParseResult::kNotANumber;
  if (!std::isfinite(*value)) return ParseResult::kNonFinite;
  return ParseResult::kOk;
}

bool LooksLikeNumber(std::string_view field) {
  double unused;
  return ParseNumber(field, &unused) != ParseResult::kNotANumber;
}

std::string Unquote(std::string_view field) {
  field = Trim(field);
  if (field.size() >= 2 && field.front() == '"' && field.back() == '"') {
    field = field.substr(1, field.size() - 2);
    // RFC 4180 doubles a quote inside a quoted field.
    std::string out;
    for (size_t i = 0; i < field.size(); ++i) {
      out.push_back(field[i]);
      if (field[i] == '"' && i + 1 < field.size() && field[i + 1] == '"') ++i;
    }
    return out;
  }
  return std::string(field);
}

bool IsBlank(std::string_view line) { return Trim(line).empty(); }

// The header row (line 1): column names, non-empty and unique, not all numbers.
bool ParseHeader(std::string_view line, const std::string& path, std::vector<std::string>* columns,
                 std::string* error) {
  columns->clear();
  std::vector<std::string_view> fields;
  SplitFields(line, &fields);
  bool all_numbers = true;
  for (std::string_view field : fields) all_numbers = all_numbers && LooksLikeNumber(field);
  if (all_numbers) {
    *error = Place(path, 1, 1) +
             "missing header: the first line holds numbers, not column names (a header row is "
             "required)";
    return false;
  }
  std::unordered_map<std::string, int> seen;
  for (size_t c = 0; c < fields.size(); ++c) {
    std::string name = Unquote(fields[c]);
    const int column = static_cast<int>(c) + 1;
    if (name.empty()) {
      *error = Place(path, 1, column) + "empty column name";
      return false;
    }
    const auto [it, inserted] = seen.emplace(name, column);
    if (!inserted) {
      *error = Place(path, 1, column) + "duplicate column name '" + name + "' (also column " +
               std::to_string(it->second) + ")";
      return false;
    }
    columns->push_back(std::move(name));
  }
  return true;
}

std::string BlankLineError(const std::string& path, long long line_number, size_t num_columns) {
  return Place(path, line_number, 1) + "blank line inside the data (expected " +
         std::to_string(num_columns) + " fields)";
}

// One data line (not blank) into row r of *values.
bool ParseRow(std::string_view line, long long line_number, const std::string& path,
              const std::vector<std::string>& columns, std::vector<std::string_view>* fields,
              Eigen::MatrixXd* values, Eigen::Index r, std::string* error) {
  const int num_columns = static_cast<int>(columns.size());
  SplitFields(line, fields);
  const int num_fields = static_cast<int>(fields->size());
  if (num_fields != num_columns) {
    // The first field that does not match: the first extra one, or the first missing one.
    const int column = num_fields > num_columns ? num_columns + 1 : num_fields + 1;
    *error = Place(path, line_number, column) + "ragged row: " + std::to_string(num_fields) +
             (num_fields == 1 ? " field" : " fields") + ", but the header has " +
             std::to_string(num_columns);
    return false;
  }
  for (int c = 0; c < num_columns; ++c) {
    double value = 0.0;
    switch (ParseNumber((*fields)[c], &value)) {
      case ParseResult::kOk:
        (*values)(r, c) = value;
        break;
      case ParseResult::kNonFinite:
        *error = Place(path, line_number, c + 1) + "non-finite value '" +
                 std::string(Trim((*fields)[c])) + "' in column '" + columns[c] + "'";
        return false;
      case ParseResult::kNotANumber: {
        const std::string_view field = Trim((*fields)[c]);
        *error = Place(path, line_number, c + 1) +
                 (field.empty() ? std::string("empty field, expected a number")
                                : "not a number: '" + std::string(field) + "'") +
                 " in column '" + columns[c] + "'";
        return false;
      }
    }
  }
  return true;
}

}  // namespace csv
}  // namespace internal

namespace {

using namespace internal::csv;  // NOLINT(build/namespaces): this file's own helpers

std::string JoinNames(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += ", ";
    out += names[i];
  }
  return out;
}

std::string QuoteIfNeeded(const std::string& name) {
  const bool needs = name.find_first_of(",\"\r\n") != std::string::npos ||
                     (!name.empty() && (name.front() == ' ' || name.back() == ' '));
  if (!needs) return name;
  std::string out = "\"";
  for (char c : name) {
    if (c == '"') out.push_back('"');
    out.push_back(c);
  }
  out.push_back('"');
  return out;
}

std::atomic<unsigned long> temp_counter{0};

// Makes a rename into path's directory durable. Failing to open the directory is not an error of
// the write that came before.
void SyncParentDirectory(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  const std::string directory = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int dir_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
}

}  // namespace

using namespace internal::csv;  // NOLINT(build/namespaces)

int Table::ColumnIndex(const std::string& name) const {
  for (size_t i = 0; i < columns.size(); ++i) {
    if (columns[i] == name) return static_cast<int>(i);
  }
  return -1;
}

bool ReadCsv(const std::string& path, Table* table, std::string* error) {
  std::ifstream stream(path, std::ios::binary);
  if (!stream) {
    *error = path + ": cannot open file: " + std::strerror(errno);
    return false;
  }
  std::ostringstream buffer;
  buffer << stream.rdbuf();
  if (stream.bad()) {
    *error = path + ": read error";
    return false;
  }
  return ParseCsv(buffer.str(), path, table, error);
}

bool ParseCsv(const std::string& content, const std::string& path, Table* table,
              std::string* error) {
  std::string_view text(content);
  if (text.size() >= 3 && text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);

  // Lines without their terminators; a final terminator does not start an extra line.
  std::vector<std::string_view> lines;
  {
    size_t start = 0;
    while (start < text.size()) {
      size_t newline = text.find('\n', start);
      if (newline == std::string_view::npos) newline = text.size();
      std::string_view line = text.substr(start, newline - start);
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      lines.push_back(line);
      start = newline + 1;
    }
  }
  // Blank trailing lines are ignored.
  while (!lines.empty() && IsBlank(lines.back())) lines.pop_back();
  if (lines.empty()) {
    *error = Place(path, 1, 1) + "empty file (a header row naming the columns is required)";
    return false;
  }
  if (IsBlank(lines[0])) {
    *error = Place(path, 1, 1) + "missing header: the first line is blank";
    return false;
  }

  table->path = path;
  if (!ParseHeader(lines[0], path, &table->columns, error)) return false;
  const int num_rows = static_cast<int>(lines.size()) - 1;
  if (num_rows == 0) {
    *error = Place(path, 2, 1) + "no data rows (the file holds only the header)";
    return false;
  }
  table->values.resize(num_rows, static_cast<Eigen::Index>(table->columns.size()));
  std::vector<std::string_view> fields;
  for (int r = 0; r < num_rows; ++r) {
    const std::string_view line = lines[r + 1];
    if (IsBlank(line)) {
      *error = BlankLineError(path, r + 2, table->columns.size());
      return false;
    }
    if (!ParseRow(line, r + 2, path, table->columns, &fields, &table->values, r, error))
      return false;
  }
  return true;
}

bool SelectColumns(const Table& table, const std::vector<std::string>& names, Eigen::MatrixXd* out,
                   std::string* error) {
  std::vector<int> indices;
  indices.reserve(names.size());
  for (const std::string& name : names) {
    const int index = table.ColumnIndex(name);
    if (index < 0) {
      *error =
          table.path + ": no column '" + name + "' (columns: " + JoinNames(table.columns) + ")";
      return false;
    }
    indices.push_back(index);
  }
  out->resize(table.values.rows(), static_cast<Eigen::Index>(indices.size()));
  for (size_t j = 0; j < indices.size(); ++j) out->col(j) = table.values.col(indices[j]);
  return true;
}

bool CheckLeverageRange(const Table& table, const std::string& name, long long first_line,
                        std::string* error) {
  const int column = table.ColumnIndex(name);
  if (column < 0) {
    Eigen::MatrixXd unused;
    return SelectColumns(table, {name}, &unused, error);
  }
  for (Eigen::Index r = 0; r < table.values.rows(); ++r) {
    const double g = table.values(r, column);
    if (g < -1.0 || g > 1.0) {
      *error = table.path + ":" + std::to_string(first_line + r) + ":" +
               std::to_string(column + 1) + ": leverage " + FormatDouble(g) + " in column '" +
               name + "' is outside [-1, 1]";
      return false;
    }
  }
  return true;
}

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> items;
  if (Trim(text).empty()) return items;
  std::vector<std::string_view> fields;
  SplitFields(text, &fields);
  for (std::string_view field : fields) items.emplace_back(Trim(field));
  return items;
}

bool WriteFileAtomically(const std::string& path, const std::string& content, std::string* error) {
  const std::string temp = path + ".tmp." + std::to_string(static_cast<long>(::getpid())) + "." +
                           std::to_string(temp_counter.fetch_add(1));
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) {
    *error = path + ": cannot create temporary file '" + temp + "': " + std::strerror(errno);
    return false;
  }
  auto fail = [&](const std::string& what) {
    const std::string reason = std::strerror(errno);
    ::close(fd);
    ::unlink(temp.c_str());
    *error = path + ": " + what + ": " + reason;
    return false;
  };
  const char* data = content.data();
  size_t remaining = content.size();
  while (remaining > 0) {
    const ssize_t written = ::write(fd, data, remaining);
    if (written < 0) {
      if (errno == EINTR) continue;
      return fail("write failed");
    }
    data += written;
    remaining -= static_cast<size_t>(written);
  }
  if (::fsync(fd) != 0) return fail("fsync failed");
  if (::close(fd) != 0) {
    const std::string reason = std::strerror(errno);
    ::unlink(temp.c_str());
    *error = path + ": close failed: " + reason;
    return false;
  }
  if (::rename(temp.c_str(), path.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    ::unlink(temp.c_str());
    *error = path + ": cannot rename the temporary file over it: " + reason;
    return false;
  }
  SyncParentDirectory(path);
  return true;
}

std::string FormatDouble(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.17g", value);
  return buffer;
}

bool WriteCsv(const std::string& path, const std::vector<std::string>& columns,
              const Eigen::MatrixXd& values, std::string* error) {
  if (static_cast<Eigen::Index>(columns.size()) != values.cols()) {
    *error = path + ": " + std::to_string(columns.size()) + " column names for a matrix with " +
             std::to_string(values.cols()) + " columns";
    return false;
  }
  if (columns.empty()) {
    *error = path + ": no columns to write";
    return false;
  }
  std::string content;
  content.reserve(static_cast<size_t>(values.size()) * 24 + 64);
  for (size_t c = 0; c < columns.size(); ++c) {
    if (c > 0) content.push_back(',');
    content += QuoteIfNeeded(columns[c]);
  }
  content.push_back('\n');
  for (Eigen::Index r = 0; r < values.rows(); ++r) {
    for (Eigen::Index c = 0; c < values.cols(); ++c) {
      if (!std::isfinite(values(r, c))) {
        *error = path + ": non-finite value in row " + std::to_string(r + 1) + ", column '" +
                 columns[c] + "'";
        return false;
      }
      if (c > 0) content.push_back(',');
      content += FormatDouble(values(r, c));
    }
    content.push_back('\n');
  }
  return WriteFileAtomically(path, content, error);
}

}  // namespace levgp

namespace levgp {

struct CsvChunkReader::Stream {
  std::ifstream file;
  std::string line;
  // The next line without its terminator; false at the end of the file.
  bool Read() {
    if (!std::getline(file, line)) return false;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return true;
  }
};

CsvChunkReader::CsvChunkReader() = default;
CsvChunkReader::~CsvChunkReader() = default;

bool CsvChunkReader::Open(const std::string& path, std::string* error) {
  path_ = path;
  rows_read_ = 0;
  line_number_ = 0;
  first_blank_ = 0;
  buffered_ = false;
  stream_ = std::make_unique<Stream>();
  stream_->file.open(path, std::ios::binary);
  if (!stream_->file) {
    *error = path + ": cannot open file: " + std::strerror(errno);
    return false;
  }
  auto read_error = [&] {
    if (!stream_->file.bad()) return false;
    *error = path + ": read error";
    return true;
  };
  if (!stream_->Read()) {
    if (read_error()) return false;
    *error = Place(path, 1, 1) + "empty file (a header row naming the columns is required)";
    return false;
  }
  line_number_ = 1;
  std::string header = stream_->line;
  if (header.size() >= 3 && header.compare(0, 3, "\xEF\xBB\xBF") == 0) header.erase(0, 3);
  // As ParseCsv: blank lines at the end do not count, so a blank first line is a missing header
  // only when something follows it, and the file is empty otherwise.
  if (IsBlank(header)) {
    while (stream_->Read()) {
      if (!IsBlank(stream_->line)) {
        *error = Place(path, 1, 1) + "missing header: the first line is blank";
        return false;
      }
    }
    if (read_error()) return false;
    *error = Place(path, 1, 1) + "empty file (a header row naming the columns is required)";
    return false;
  }
  if (!ParseHeader(header, path, &columns_, error)) return false;
  // Read ahead to the first data line, which must exist.
  while (stream_->Read()) {
    ++line_number_;
    if (IsBlank(stream_->line)) {
      if (first_blank_ == 0) first_blank_ = line_number_;
      continue;
    }
    buffered_ = true;
    buffered_line_ = stream_->line;
    return true;
  }
  if (read_error()) return false;
  *error = Place(path, 2, 1) + "no data rows (the file holds only the header)";
  return false;
}

bool CsvChunkReader::Next(int max_rows, Table* table, std::string* error) {
  table->path = path_;
  table->columns = columns_;
  const Eigen::Index num_columns = static_cast<Eigen::Index>(columns_.size());
  table->values.resize(std::max(max_rows, 0), num_columns);
  if (!stream_) {
    table->values.resize(0, num_columns);
    return true;
  }
  std::vector<std::string_view> fields;
  int count = 0;
  while (count < max_rows) {
    std::string_view line;
    if (buffered_) {
      buffered_ = false;
      line = buffered_line_;
    } else if (stream_->Read()) {
      ++line_number_;
      line = stream_->line;
    } else {
      if (stream_->file.bad()) {
        *error = path_ + ": read error";
        return false;
      }
      break;
    }
    if (IsBlank(line)) {
      if (first_blank_ == 0) first_blank_ = line_number_;
      continue;
    }
    if (first_blank_ != 0) {
      *error = BlankLineError(path_, first_blank_, columns_.size());
      return false;
    }
    if (!ParseRow(line, line_number_, path_, columns_, &fields, &table->values, count, error))
      return false;
    ++count;
  }
  table->values.conservativeResize(count, num_columns);
  rows_read_ += count;
  return true;
}

AtomicFileWriter::~AtomicFileWriter() { Abort(); }

bool AtomicFileWriter::Open(const std::string& path, std::string* error) {
  Abort();
  path_ = path;
  temp_ = path + ".tmp." + std::to_string(static_cast<long>(::getpid())) + "." +
          std::to_string(temp_counter.fetch_add(1));
  fd_ = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    *error = path + ": cannot create temporary file '" + temp_ + "': " + std::strerror(errno);
    temp_.clear();
    return false;
  }
  return true;
}

bool AtomicFileWriter::Write(const std::string& text, std::string* error) {
  if (fd_ < 0) {
    *error = path_ + ": the writer is not open";
    return false;
  }
  const char* data = text.data();
  size_t remaining = text.size();
  while (remaining > 0) {
    const ssize_t written = ::write(fd_, data, remaining);
    if (written < 0) {
      if (errno == EINTR) continue;  // a signal (SIGINT) arrived: the write is retried
      *error = path_ + ": write failed: " + std::strerror(errno);
      Abort();
      return false;
    }
    data += written;
    remaining -= static_cast<size_t>(written);
  }
  return true;
}

bool AtomicFileWriter::Commit(std::string* error) {
  if (fd_ < 0) {
    *error = path_ + ": the writer is not open";
    return false;
  }
  auto fail = [&](const std::string& what) {
    *error = path_ + ": " + what + ": " + std::strerror(errno);
    Abort();
    return false;
  };
  if (::fsync(fd_) != 0) return fail("fsync failed");
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0) return fail("close failed");
  if (::rename(temp_.c_str(), path_.c_str()) != 0)
    return fail("cannot rename the temporary file over it");
  temp_.clear();
  SyncParentDirectory(path_);
  return true;
}

void AtomicFileWriter::Abort() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  if (!temp_.empty()) ::unlink(temp_.c_str());
  temp_.clear();
}

bool CsvWriter::Open(const std::string& path, const std::vector<std::string>& columns,
                     std::string* error) {
  Abort();
  if (columns.empty()) {
    *error = path + ": no columns to write";
    return false;
  }
  columns_ = columns;
  rows_ = 0;
  if (!file_.Open(path, error)) return false;
  std::string header;
  for (size_t c = 0; c < columns.size(); ++c) {
    if (c > 0) header.push_back(',');
    header += QuoteIfNeeded(columns[c]);
  }
  header.push_back('\n');
  return file_.Write(header, error);
}

bool CsvWriter::Append(const Eigen::MatrixXd& values, std::string* error) {
  if (!file_.is_open()) {
    *error = file_.path() + ": the writer is not open";
    return false;
  }
  if (static_cast<Eigen::Index>(columns_.size()) != values.cols()) {
    *error = file_.path() + ": " + std::to_string(columns_.size()) +
             " column names for a matrix with " + std::to_string(values.cols()) + " columns";
    Abort();
    return false;
  }
  std::string content;
  content.reserve(static_cast<size_t>(values.size()) * 24 + 64);
  for (Eigen::Index r = 0; r < values.rows(); ++r) {
    for (Eigen::Index c = 0; c < values.cols(); ++c) {
      if (!std::isfinite(values(r, c))) {
        *error = file_.path() + ": non-finite value in row " + std::to_string(rows_ + r + 1) +
                 ", column '" + columns_[c] + "'";
        Abort();
        return false;
      }
      if (c > 0) content.push_back(',');
      content += FormatDouble(values(r, c));
    }
    content.push_back('\n');
  }
  rows_ += values.rows();
  return file_.Write(content, error);
}

bool CsvWriter::Commit(std::string* error) { return file_.Commit(error); }

}  // namespace levgp
