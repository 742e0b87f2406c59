#include "levgp/io/csv_parts.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <limits>

#include "csv_text.h"

namespace levgp {
namespace {

using internal::csv::BlankLineError;
using internal::csv::IsBlank;
using internal::csv::Place;

constexpr size_t kChunk = 1 << 16;

// A read-only file descriptor, closed on every path out.
struct File {
  int fd = -1;
  ~File() {
    if (fd >= 0) ::close(fd);
  }
};

// Appends bytes [offset, offset + length) of the file to *out; false on a read error.
bool ReadAt(int fd, unsigned long long offset, size_t length, std::string* out) {
  const size_t old = out->size();
  out->resize(old + length);
  size_t done = 0;
  while (done < length) {
    const ssize_t got =
        ::pread(fd, &(*out)[old + done], length - done, static_cast<off_t>(offset + done));
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) return false;
    done += static_cast<size_t>(got);
  }
  return true;
}

// The offset just past the first '\n' at or after `from` (or `size` when there is none).
bool PastNewline(int fd, unsigned long long from, unsigned long long size,
                 unsigned long long* past) {
  std::string chunk;
  while (from < size) {
    chunk.clear();
    const size_t length = static_cast<size_t>(std::min<unsigned long long>(kChunk, size - from));
    if (!ReadAt(fd, from, length, &chunk)) return false;
    const size_t newline = chunk.find('\n');
    if (newline != std::string::npos) {
      *past = from + newline + 1;
      return true;
    }
    from += length;
  }
  *past = size;
  return true;
}

std::string_view LineAt(const std::string& text, size_t start) {
  size_t end = text.find('\n', start);
  if (end == std::string::npos) end = text.size();
  std::string_view line(text.data() + start, end - start);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

}  // namespace

bool CsvPartReader::Open(const std::string& path, int part, int parts, std::string* error) {
  path_ = path;
  columns_.clear();
  text_.clear();
  line_starts_.clear();
  header_blank_ = false;
  if (parts < 1 || part < 0 || part >= parts) {
    *error = path + ": part " + std::to_string(part) + " of " + std::to_string(parts);
    return false;
  }
  File file;
  file.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  struct stat info {};
  if (file.fd < 0 || ::fstat(file.fd, &info) != 0) {
    *error = path + ": cannot open file: " + std::strerror(errno);
    return false;
  }
  const auto size = static_cast<unsigned long long>(info.st_size);
  const std::string read_error = path + ": read error";
  // The header: line 1, without its terminator and a UTF-8 byte-order mark.
  unsigned long long header_end = 0;
  if (!PastNewline(file.fd, 0, size, &header_end)) {
    *error = read_error;
    return false;
  }
  std::string header;
  if (!ReadAt(file.fd, 0, static_cast<size_t>(header_end), &header)) {
    *error = read_error;
    return false;
  }
  std::string_view first = LineAt(header, 0);
  if (first.size() >= 3 && first.substr(0, 3) == "\xEF\xBB\xBF") first.remove_prefix(3);
  header_blank_ = IsBlank(first);
  if (!header_blank_ && !internal::csv::ParseHeader(first, path, &columns_, error)) return false;

  // The part's lines: those starting in [begin, end), the header's excepted.
  const unsigned long long begin =
      static_cast<unsigned long long>(static_cast<long double>(size) * part / parts);
  const unsigned long long end =
      part + 1 == parts
          ? size
          : static_cast<unsigned long long>(static_cast<long double>(size) * (part + 1) / parts);
  unsigned long long start = std::max(begin, header_end);
  if (start > header_end) {
    // A line starts at `start` only when the byte before ends one.
    std::string before;
    if (!ReadAt(file.fd, start - 1, 1, &before)) {
      *error = read_error;
      return false;
    }
    if (before[0] != '\n' && !PastNewline(file.fd, start, size, &start)) {
      *error = read_error;
      return false;
    }
  }
  if (start >= end) return true;
  // To the end of the line that holds the range's last byte.
  unsigned long long stop = end;
  if (end < size) {
    std::string last;
    if (!ReadAt(file.fd, end - 1, 1, &last)) {
      *error = read_error;
      return false;
    }
    if (last[0] != '\n' && !PastNewline(file.fd, end, size, &stop)) {
      *error = read_error;
      return false;
    }
  }
  if (stop - start > std::numeric_limits<size_t>::max() / 2) {
    *error = path + ": part " + std::to_string(part) + " is too large to read";
    return false;
  }
  if (!ReadAt(file.fd, start, static_cast<size_t>(stop - start), &text_)) {
    *error = read_error;
    return false;
  }
  for (size_t at = 0; at < text_.size();) {
    line_starts_.push_back(at);
    const size_t newline = text_.find('\n', at);
    if (newline == std::string::npos) break;
    at = newline + 1;
  }
  return true;
}

void CsvPartReader::Parse(long long first_line, Eigen::MatrixXd* values, CsvPartStatus* status) {
  *status = CsvPartStatus();
  const Eigen::Index num_columns = static_cast<Eigen::Index>(columns_.size());
  values->resize(header_blank_ ? 0 : static_cast<Eigen::Index>(line_starts_.size()), num_columns);
  std::vector<std::string_view> fields;
  Eigen::Index rows = 0;
  for (size_t l = 0; l < line_starts_.size(); ++l) {
    const long long line_number = first_line + static_cast<long long>(l);
    const std::string_view line = LineAt(text_, line_starts_[l]);
    if (IsBlank(line)) {
      if (status->first_blank == 0) status->first_blank = line_number;
      continue;
    }
    status->last_data = line_number;
    if (header_blank_) continue;  // nothing to parse against: MergeCsvParts refuses the header
    if (!internal::csv::ParseRow(line, line_number, path_, columns_, &fields, values, rows,
                                 &status->error)) {
      status->error_line = line_number;
      break;
    }
    ++rows;
  }
  values->conservativeResize(rows, num_columns);
  text_.clear();
  text_.shrink_to_fit();
  line_starts_.clear();
  line_starts_.shrink_to_fit();
}

bool MergeCsvParts(const std::string& path, bool header_blank, size_t num_columns,
                   const std::vector<CsvPartStatus>& parts, std::string* error) {
  long long first_blank = 0, last_data = 0, error_line = 0;
  const std::string* row_error = nullptr;
  for (const CsvPartStatus& part : parts) {
    if (first_blank == 0) first_blank = part.first_blank;
    last_data = std::max(last_data, part.last_data);
    if (error_line == 0 && part.error_line != 0) {
      error_line = part.error_line;
      row_error = &part.error;
    }
  }
  if (header_blank) {
    *error = Place(path, 1, 1) + (last_data > 0
                                      ? "missing header: the first line is blank"
                                      : "empty file (a header row naming the columns is required)");
    return false;
  }
  if (last_data == 0) {
    *error = Place(path, 2, 1) + "no data rows (the file holds only the header)";
    return false;
  }
  // As ReadCsv meets them, line by line: a blank line with data after it, or a refused row.
  if (first_blank != 0 && first_blank < last_data &&
      (error_line == 0 || first_blank < error_line)) {
    *error = BlankLineError(path, first_blank, num_columns);
    return false;
  }
  if (error_line != 0) {
    *error = *row_error;
    return false;
  }
  return true;
}

bool ReadCsvInParts(const std::string& path, int parts, Eigen::MatrixXd* values,
                    std::string* error) {
  if (parts < 1) return CsvPartReader().Open(path, 0, parts, error);  // refuses the count
  std::vector<CsvPartReader> readers(static_cast<size_t>(parts));
  for (int p = 0; p < parts; ++p)
    if (!readers[p].Open(path, p, parts, error)) return false;
  std::vector<CsvPartStatus> statuses(parts);
  std::vector<Eigen::MatrixXd> blocks(parts);
  long long first_line = 2;
  Eigen::Index rows = 0;
  for (int p = 0; p < parts; ++p) {
    const long long lines = readers[p].lines();
    readers[p].Parse(first_line, &blocks[p], &statuses[p]);
    first_line += lines;
    rows += blocks[p].rows();
  }
  if (!MergeCsvParts(path, readers[0].header_blank(), readers[0].columns().size(), statuses, error))
    return false;
  values->resize(rows, static_cast<Eigen::Index>(readers[0].columns().size()));
  Eigen::Index at = 0;
  for (const Eigen::MatrixXd& block : blocks) {
    values->middleRows(at, block.rows()) = block;
    at += block.rows();
  }
  return true;
}

}  // namespace levgp
