#include "levgp/io/rank_data.h"

#include <algorithm>
#include <limits>
#include <utility>

#include "levgp/io/csv_parts.h"
#include "levgp/io/dataset_io.h"
#include "levgp/linalg/rank_tasks.h"

namespace levgp {
namespace {

// The request as one text for BroadcastText: each field as its length, a colon and its bytes.
void AppendField(const std::string& field, std::string* text) {
  *text += std::to_string(field.size()) + ":" + field;
}

bool NextField(const std::string& text, size_t* at, std::string* field) {
  const size_t colon = text.find(':', *at);
  if (colon == std::string::npos) return false;
  const size_t size = std::stoul(text.substr(*at, colon - *at));
  *field = text.substr(colon + 1, size);
  *at = colon + 1 + size;
  return true;
}

std::string Encode(const RankDataRequest& request) {
  std::string text;
  AppendField(request.path, &text);
  AppendField(request.leverage, &text);
  AppendField(std::to_string(request.inputs.size()), &text);
  for (const std::string& name : request.inputs) AppendField(name, &text);
  AppendField(std::to_string(request.outputs.size()), &text);
  for (const std::string& name : request.outputs) AppendField(name, &text);
  return text;
}

RankDataRequest Decode(const std::string& text) {
  RankDataRequest request;
  size_t at = 0;
  std::string count;
  NextField(text, &at, &request.path);
  NextField(text, &at, &request.leverage);
  for (std::vector<std::string>* names : {&request.inputs, &request.outputs}) {
    NextField(text, &at, &count);
    names->resize(std::stoul(count));
    for (std::string& name : *names) NextField(text, &at, &name);
  }
  return request;
}

// Rank 0's *error: the message of the lowest rank that failed. True on every rank when none did.
bool AllSucceeded(bool ok, const std::string& message, std::string* error) {
  const long long failed = SumOverRanks(ok ? 0LL : 1LL);
  if (failed == 0) return true;
  const std::vector<std::string> messages = GatherTexts(ok ? std::string() : message);
  for (const std::string& text : messages) {
    if (!text.empty()) {
      *error = text;
      break;
    }
  }
  return false;
}

// The part of the file this rank reads, on every rank. False on every rank (rank 0 with the
// message) when the file is refused; then nothing is kept.
bool ReadPart(const RankDataRequest& request, RankSamples* samples, std::string* error) {
  const int rank = RankIndex();
  const int ranks = RankCount();
  std::string message;
  CsvPartReader reader;
  const bool opened = reader.Open(request.path, rank, ranks, &message);
  if (!AllSucceeded(opened, message, error)) return false;

  const long long first_line = 2 + SumOverRanksBefore(reader.lines());
  Table table;
  table.path = request.path;
  table.columns = reader.columns();
  CsvPartStatus status;
  reader.Parse(first_line, &table.values, &status);
  // Rank 0 judges the whole file from every part's status, as ReadCsv would have.
  const std::vector<double> found =
      GatherValues({static_cast<double>(status.first_blank), static_cast<double>(status.last_data),
                    static_cast<double>(status.error_line)});
  const std::vector<std::string> row_errors = GatherTexts(status.error);
  long long verdict = 1;
  if (rank == 0) {
    std::vector<CsvPartStatus> parts(ranks);
    for (int r = 0; r < ranks; ++r) {
      parts[r].first_blank = static_cast<long long>(found[3 * r]);
      parts[r].last_data = static_cast<long long>(found[3 * r + 1]);
      parts[r].error_line = static_cast<long long>(found[3 * r + 2]);
      parts[r].error = row_errors[r];
    }
    verdict =
        MergeCsvParts(request.path, reader.header_blank(), reader.columns().size(), parts, error)
            ? 1
            : 0;
  }
  BroadcastValue(&verdict);
  if (verdict == 0) return false;

  // Every rank read the same header, so a missing column is missing on all of them alike.
  RankBlock block;
  Eigen::MatrixXd inputs, outputs, leverage;
  bool selected = SelectColumns(table, request.inputs, &inputs, &message) &&
                  SelectColumns(table, request.outputs, &outputs, &message);
  if (selected && !request.leverage.empty())
    selected = SelectColumns(table, {request.leverage}, &leverage, &message);
  if (!AllSucceeded(selected, message, error)) return false;

  // A leverage outside [-1, 1]: the first in the file (the lowest rank's first) is reported.
  const int rows = table.num_rows();
  const bool in_range =
      request.leverage.empty() || CheckLeverageRange(table, request.leverage, first_line, &message);
  if (!AllSucceeded(in_range, message, error)) return false;

  block.first_row = SumOverRanksBefore(rows);
  block.dims = static_cast<int>(inputs.cols());
  block.outputs = static_cast<int>(outputs.cols());
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const RowMajor x = inputs, y = outputs;
  table.values.resize(0, 0);
  block.inputs.assign(x.data(), x.data() + x.size());
  block.values.assign(y.data(), y.data() + y.size());
  if (!request.leverage.empty()) block.leverage.assign(leverage.data(), leverage.data() + rows);
  samples->n = SumOverRanks(static_cast<long long>(rows));
  samples->dims = block.dims;
  samples->outputs = block.outputs;
  samples->has_leverage = !request.leverage.empty();
  samples->handle = StoreRankBlock(std::move(block));
  return true;
}

void ReadTask() {
  std::string text;
  BroadcastText(&text);
  RankSamples samples;
  std::string error;
  ReadPart(Decode(text), &samples, &error);  // rank 0 reports
}

constexpr int kReadCsvTask = 2;
[[maybe_unused]] const bool kReadRegistered = (RegisterRankTask(kReadCsvTask, &ReadTask), true);

std::vector<double> LeverageOf(long long handle) {
  const RankBlock* block = FindRankBlock(static_cast<int>(handle));
  if (block == nullptr) return {};
  if (!block->leverage.empty()) return GatherValues(block->leverage);
  return GatherValues(std::vector<double>(static_cast<size_t>(block->rows()), 1.0));
}

void GatherLeverageTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  LeverageOf(handle);
}

constexpr int kGatherLeverageTask = 3;
[[maybe_unused]] const bool kGatherRegistered =
    (RegisterRankTask(kGatherLeverageTask, &GatherLeverageTask), true);

}  // namespace

Eigen::VectorXd GatherLeverage(const RankSamples& samples) {
  StartRankTask(kGatherLeverageTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  const std::vector<double> all = LeverageOf(handle);
  return Eigen::Map<const Eigen::VectorXd>(all.data(), static_cast<Eigen::Index>(all.size()));
}

bool ReadCsvOnRanks(const RankDataRequest& request, RankSamples* samples, std::string* error) {
  *samples = RankSamples();
  StartRankTask(kReadCsvTask);
  std::string text = Encode(request);
  BroadcastText(&text);
  return ReadPart(request, samples, error);
}

}  // namespace levgp
