// libFuzzer target: the model loader (ParseModel is LoadModel on bytes in memory). A document that
// loads must predict finite values; anything else must fail with a message naming the file.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>

#include "levgp/io/model_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::unique_ptr<levgp::LeveragedGP> model;
  levgp::ModelMetadata meta;
  std::string error;
  if (levgp::ParseModel(text, "fuzz.json", &model, &meta, &error)) {
    if (!model || !model->is_conditioned()) std::abort();
    levgp::Prediction prediction;
    const Eigen::MatrixXd test = model->inputs().topRows(1);
    if (!model->Predict(test, &prediction, &error)) std::abort();
    if (!prediction.mean.allFinite() || !prediction.variance.allFinite()) std::abort();
  } else if (error.rfind("fuzz.json: ", 0) != 0) {
    std::abort();
  }
  return 0;
}
