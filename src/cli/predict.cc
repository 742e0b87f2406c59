// levgp predict: mean and variances of a saved model at the inputs of a CSV file.
#include "commands.h"
#include "levgp/io/model_io.h"
#include "levgp/model/leveraged_gp.h"

namespace levgp {
namespace cli {

int RunPredict(const PredictArgs& args) {
  std::string error;
  if (!CheckWritable(args.out, &error)) return Fail(kExitUsage, "--out: " + error);
  std::unique_ptr<LeveragedGP> model;
  ModelMetadata meta;
  if (!LoadModel(args.model, &model, &meta, &error)) return Fail(kExitUsage, error);

  Table table;
  Eigen::MatrixXd inputs;
  if (!ReadCsv(args.data, &table, &error) ||
      !SelectColumns(table, meta.input_columns, &inputs, &error)) {
    return Fail(kExitUsage, error);
  }
  Prediction prediction;
  const bool ok = args.mean_only ? model->PredictMean(inputs, &prediction.mean, &error)
                                 : model->Predict(inputs, &prediction, &error);
  if (!ok) return Fail(kExitFailure, "prediction failed: " + error);
  const Eigen::Index n = inputs.rows();
  const Eigen::Index m = static_cast<Eigen::Index>(meta.output_columns.size());
  const Eigen::Index variances = args.mean_only ? 0 : n;
  if (prediction.mean.rows() != n || prediction.mean.cols() != m ||
      prediction.variance.size() != variances || prediction.noisy_variance.size() != variances) {
    return Fail(kExitFailure, "prediction has unexpected dimensions");
  }

  const int per_output = args.mean_only ? 1 : 3;
  std::vector<std::string> columns;
  Eigen::MatrixXd values(n, per_output * m);
  for (Eigen::Index o = 0; o < m; ++o) {
    const std::string& name = meta.output_columns[o];
    columns.push_back(name + "_mean");
    values.col(per_output * o) = prediction.mean.col(o);
    if (args.mean_only) continue;
    columns.push_back(name + "_var");
    columns.push_back(name + "_noisy_var");
    values.col(3 * o + 1) = prediction.variance;
    values.col(3 * o + 2) = prediction.noisy_variance;
  }
  if (!WriteCsv(args.out, columns, values, &error)) return Fail(kExitFailure, error);
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
