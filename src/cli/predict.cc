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
  if (!model->Predict(inputs, &prediction, &error)) {
    return Fail(kExitFailure, "prediction failed: " + error);
  }
  const Eigen::Index n = inputs.rows();
  const Eigen::Index m = static_cast<Eigen::Index>(meta.output_columns.size());
  if (prediction.mean.rows() != n || prediction.mean.cols() != m ||
      prediction.variance.size() != n || prediction.noisy_variance.size() != n) {
    return Fail(kExitFailure, "prediction has unexpected dimensions");
  }

  std::vector<std::string> columns;
  Eigen::MatrixXd values(n, 3 * m);
  for (Eigen::Index o = 0; o < m; ++o) {
    const std::string& name = meta.output_columns[o];
    columns.push_back(name + "_mean");
    columns.push_back(name + "_var");
    columns.push_back(name + "_noisy_var");
    values.col(3 * o) = prediction.mean.col(o);
    values.col(3 * o + 1) = prediction.variance;
    values.col(3 * o + 2) = prediction.noisy_variance;
  }
  if (!WriteCsv(args.out, columns, values, &error)) return Fail(kExitFailure, error);
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
