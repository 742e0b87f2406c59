// levgp predict: mean and variances of a saved model at the inputs of a CSV file.
#include <cstdio>

#include "commands.h"
#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"

namespace levgp {
namespace cli {
namespace {

// Test rows read, predicted and written at a time: memory then holds one chunk of inputs and
// predictions (a few MB) whatever the size of the test file, and a signal is honoured between
// chunks and between the model's own batches of 256 (512 full-scale) inside one.
constexpr int kChunkRows = 1 << 16;

}  // namespace

int RunPredict(const PredictArgs& args) {
  std::string error;
  if (!CheckWritable(args.out, &error)) return Fail(kExitUsage, "--out: " + error);
  // From before the model loads (it refactorises K: seconds for a dense model of thousands of
  // samples), so that a signal then is honoured as one later is, not by the default action.
  const InterruptScope interrupt_scope;
  std::unique_ptr<LeveragedGP> model;
  ModelMetadata meta;
  if (!LoadModel(args.model, &model, &meta, &error)) return Fail(kExitUsage, error);
  model->set_should_stop(&Interrupted);
  auto interrupted = [] { return Fail(kExitInterrupted, "interrupted: no predictions written"); };
  CsvChunkReader reader;
  if (!reader.Open(args.data, &error)) return Fail(kExitUsage, error);
  const Eigen::Index m = static_cast<Eigen::Index>(meta.output_columns.size());
  const int per_output = args.mean_only ? 1 : 3;
  std::vector<std::string> columns;
  for (Eigen::Index o = 0; o < m; ++o) {
    const std::string& name = meta.output_columns[o];
    columns.push_back(name + "_mean");
    if (args.mean_only) continue;
    columns.push_back(name + "_var");
    columns.push_back(name + "_noisy_var");
  }
  // The predictions go to a temporary file beside --out, renamed over it once all are written;
  // any failure or a signal removes it (CsvWriter's destructor), so --out is whole or untouched.
  CsvWriter writer;
  if (!writer.Open(args.out, columns, &error)) return Fail(kExitFailure, error);
  Table chunk;
  Eigen::MatrixXd inputs;
  for (;;) {
    if (Interrupted()) return interrupted();
    if (!reader.Next(kChunkRows, &chunk, &error)) return Fail(kExitUsage, error);
    const Eigen::Index n = chunk.values.rows();
    if (n == 0) break;
    if (!SelectColumns(chunk, meta.input_columns, &inputs, &error)) return Fail(kExitUsage, error);
    Prediction prediction;
    const bool ok = args.mean_only ? model->PredictMean(inputs, &prediction.mean, &error)
                                   : model->Predict(inputs, &prediction, &error);
    if (Interrupted()) return interrupted();
    if (!ok) return Fail(kExitFailure, "prediction failed: " + error);
    const Eigen::Index variances = args.mean_only ? 0 : n * m;
    if (prediction.mean.rows() != n || prediction.mean.cols() != m ||
        prediction.variance.size() != variances || prediction.noisy_variance.size() != variances) {
      return Fail(kExitFailure, "prediction has unexpected dimensions");
    }
    Eigen::MatrixXd values(n, per_output * m);
    for (Eigen::Index o = 0; o < m; ++o) {
      values.col(per_output * o) = prediction.mean.col(o);
      if (args.mean_only) continue;
      values.col(3 * o + 1) = prediction.variance.col(o);
      values.col(3 * o + 2) = prediction.noisy_variance.col(o);
    }
    if (!writer.Append(values, &error)) return Fail(kExitFailure, error);
  }
  if (Interrupted()) return interrupted();
  if (!writer.Commit(&error)) return Fail(kExitFailure, error);
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
