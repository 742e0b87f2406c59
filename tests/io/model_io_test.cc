#include "levgp/io/model_io.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>

#include "levgp/io/dataset_io.h"
#include "levgp/model/leveraged_gp.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

using Json = nlohmann::json;

class ModelIoTest : public testing_support::TempDirTest {
 protected:
  ModelIoTest() : TempDirTest("levgp_model_io") {}

  void SetUp() override {
    TempDirTest::SetUp();
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::normal_distribution<double> normal(0.0, 1.0);
    const int n = 40;
    inputs_.resize(n, 2);
    outputs_.resize(n, 2);
    leverage_.resize(n);
    for (int i = 0; i < n; ++i) {
      inputs_(i, 0) = unit(rng);
      inputs_(i, 1) = unit(rng);
      outputs_(i, 0) = std::sin(3.0 * inputs_(i, 0)) + 0.1 * normal(rng);
      outputs_(i, 1) = std::cos(2.0 * inputs_(i, 1)) + 0.1 * normal(rng);
      // Leverages that do not print shortly, to exercise the round trip of doubles.
      leverage_[i] = 1.0 - unit(rng) / 3.0;
    }
    leverage_[3] = -1.0;
    test_inputs_ = Eigen::MatrixXd::Random(25, 2);
  }

  static ModelMetadata Meta() {
    ModelMetadata meta;
    meta.input_columns = {"x1", "x2"};
    meta.output_columns = {"ya", "yb"};
    meta.description = "test model";
    return meta;
  }

  void ExpectSamePredictions(const LeveragedGP& live, const LeveragedGP& loaded) {
    Prediction a, b;
    std::string error;
    ASSERT_TRUE(live.Predict(test_inputs_, &a, &error)) << error;
    ASSERT_TRUE(loaded.Predict(test_inputs_, &b, &error)) << error;
    ASSERT_EQ(a.mean.rows(), b.mean.rows());
    ASSERT_EQ(a.mean.cols(), b.mean.cols());
    for (Eigen::Index i = 0; i < a.mean.size(); ++i) EXPECT_EQ(a.mean.data()[i], b.mean.data()[i]);
    for (Eigen::Index i = 0; i < a.variance.size(); ++i) {
      EXPECT_EQ(a.variance(i), b.variance(i));
      EXPECT_EQ(a.noisy_variance(i), b.noisy_variance(i));
    }
  }

  // Saves a conditioned SE model and returns its JSON document.
  Json SavedDocument(const std::string& path) {
    LeveragedGP model(Kernel::SquaredExponential(0.7, 0.09, 0.02), LeveragedGP::Options());
    std::string error;
    EXPECT_TRUE(model.Condition(inputs_, outputs_, leverage_, &error)) << error;
    EXPECT_TRUE(SaveModel(model, Meta(), path, &error)) << error;
    return Json::parse(ReadText(path));
  }

  // Writes `document` and expects LoadModel to fail with an error containing `fragment`.
  void ExpectLoadError(const Json& document, const std::string& fragment) {
    ExpectLoadErrorOfFile(WriteText("broken.json", document.dump()), fragment);
  }

  void ExpectLoadErrorOfFile(const std::string& path, const std::string& fragment) {
    std::unique_ptr<LeveragedGP> model;
    ModelMetadata meta;
    std::string error;
    EXPECT_FALSE(LoadModel(path, &model, &meta, &error));
    EXPECT_EQ(model, nullptr);
    EXPECT_EQ(error.rfind(path + ": ", 0), 0u) << error;
    EXPECT_NE(error.find(fragment), std::string::npos) << "error: " << error;
  }

  Eigen::MatrixXd inputs_, outputs_, test_inputs_;
  Eigen::VectorXd leverage_;
};

TEST_F(ModelIoTest, ConditionedSquaredExponentialRoundTripsBitForBit) {
  LeveragedGP::Options options;
  options.model.modulation = Modulation::kLinear;
  LeveragedGP live(Kernel::SquaredExponential(0.7, 0.09, 0.02), options);
  std::string error;
  ASSERT_TRUE(live.Condition(inputs_, outputs_, leverage_, &error)) << error;
  const std::string path = Path("se.json");
  ASSERT_TRUE(SaveModel(live, Meta(), path, &error)) << error;

  std::unique_ptr<LeveragedGP> loaded;
  ModelMetadata meta;
  ASSERT_TRUE(LoadModel(path, &loaded, &meta, &error)) << error;
  ASSERT_NE(loaded, nullptr);
  EXPECT_EQ(meta.input_columns, Meta().input_columns);
  EXPECT_EQ(meta.output_columns, Meta().output_columns);
  EXPECT_EQ(meta.description, "test model");
  EXPECT_EQ(loaded->options().model.modulation, Modulation::kLinear);
  EXPECT_EQ(loaded->kernel().type(), KernelType::kSquaredExponential);
  EXPECT_EQ(loaded->kernel().signal_variance(), 0.7);
  EXPECT_EQ(loaded->kernel().length_scale2(), 0.09);
  EXPECT_EQ(loaded->kernel().noise_variance(), 0.02);
  ASSERT_EQ(loaded->leverage().size(), leverage_.size());
  for (Eigen::Index i = 0; i < leverage_.size(); ++i)
    EXPECT_EQ(loaded->leverage()[i], leverage_[i]);
  for (Eigen::Index i = 0; i < inputs_.size(); ++i) {
    EXPECT_EQ(loaded->inputs().data()[i], inputs_.data()[i]);
  }
  for (Eigen::Index i = 0; i < outputs_.size(); ++i) {
    EXPECT_EQ(loaded->outputs().data()[i], outputs_.data()[i]);
  }
  ExpectSamePredictions(live, *loaded);

  const Json document = Json::parse(ReadText(path));
  EXPECT_EQ(document["format"], "levgp-model");
  EXPECT_EQ(document["format_version"], 1);
  EXPECT_EQ(document["kernel"]["hyperparameters"]["l2"], 0.09);
  EXPECT_EQ(document["kernel"]["hyperparameter_names"], Json({"g2", "l2", "w2"}));
}

TEST_F(ModelIoTest, WendlandWithArdScalesRoundTrips) {
  Kernel kernel = Kernel::Wendland(1.3, 0.8, 0.01, /*smoothness=*/2);
  kernel.set_input_scales({0.5, 1.7});
  LeveragedGP::Options options;
  options.likelihood.solver = SolverType::kDense;
  LeveragedGP live(kernel, options);
  std::string error;
  ASSERT_TRUE(live.Condition(inputs_, outputs_, leverage_, &error)) << error;
  const std::string path = Path("wendland.json");
  ASSERT_TRUE(SaveModel(live, ModelMetadata(), path, &error)) << error;
  std::unique_ptr<LeveragedGP> loaded;
  ModelMetadata meta;
  ASSERT_TRUE(LoadModel(path, &loaded, &meta, &error)) << error;
  EXPECT_EQ(meta.input_columns, (std::vector<std::string>{"x1", "x2"}));
  EXPECT_EQ(meta.output_columns, (std::vector<std::string>{"y1", "y2"}));
  EXPECT_EQ(loaded->kernel().type(), KernelType::kWendland);
  EXPECT_EQ(loaded->kernel().smoothness(), 2);
  EXPECT_EQ(loaded->kernel().support_radius(), 0.8);
  EXPECT_EQ(loaded->kernel().input_scales(), (std::vector<double>{0.5, 1.7}));
  EXPECT_EQ(loaded->options().likelihood.solver, SolverType::kDense);
  ExpectSamePredictions(live, *loaded);
}

TEST_F(ModelIoTest, MaternRoundTripsWithItsSmoothness) {
  for (int smoothness = 0; smoothness < 3; ++smoothness) {
    const Kernel kernel = Kernel::Matern(1.3, 0.07, 0.01, smoothness);
    LeveragedGP live(kernel, LeveragedGP::Options());
    std::string error;
    ASSERT_TRUE(live.Condition(inputs_, outputs_, leverage_, &error)) << error;
    const std::string path = Path("matern.json");
    ASSERT_TRUE(SaveModel(live, ModelMetadata(), path, &error)) << error;
    std::unique_ptr<LeveragedGP> loaded;
    ModelMetadata meta;
    ASSERT_TRUE(LoadModel(path, &loaded, &meta, &error)) << error;
    EXPECT_EQ(loaded->kernel().Name(), kernel.Name());
    EXPECT_EQ(loaded->kernel().length_scale2(), 0.07);
    ExpectSamePredictions(live, *loaded);
  }
}

TEST_F(ModelIoTest, FittedModelRoundTripsBitForBit) {
  LeveragedGP::Options options;
  options.search.proximal.max_iterations = 50;
  LeveragedGP live(Kernel::SquaredExponential(1.0, 0.1, 0.01), options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(live.Fit(inputs_, outputs_, &summary)) << summary.message;
  const std::string path = Path("fitted.json");
  std::string error;
  ASSERT_TRUE(SaveModel(live, Meta(), path, &error)) << error;
  std::unique_ptr<LeveragedGP> loaded;
  ASSERT_TRUE(LoadModel(path, &loaded, nullptr, &error)) << error;
  for (Eigen::Index i = 0; i < live.leverage().size(); ++i) {
    EXPECT_EQ(loaded->leverage()[i], live.leverage()[i]);
  }
  ExpectSamePredictions(live, *loaded);
}

// The output-scale rule travels with the model wherever it changes it: with several outputs (the
// scales) and with one output under kStandard (the centre is the mean, not the median).
TEST_F(ModelIoTest, OutputScaleRoundTripsForOneOutputAndForTwo) {
  for (const OutputScale scale : {OutputScale::kStandard, OutputScale::kRobust}) {
    for (const int outputs : {1, 2}) {
      LeveragedGP::Options options;
      options.model.output_scale = scale;
      LeveragedGP live(Kernel::SquaredExponential(0.7, 0.09, 0.02), options);
      std::string error;
      const Eigen::MatrixXd y = outputs_.leftCols(outputs);
      ASSERT_TRUE(live.Condition(inputs_, y, leverage_, &error)) << error;
      const std::string path = Path("scale.json");
      ModelMetadata meta = Meta();
      meta.output_columns.resize(outputs);
      ASSERT_TRUE(SaveModel(live, meta, path, &error)) << error;
      std::unique_ptr<LeveragedGP> loaded;
      ASSERT_TRUE(LoadModel(path, &loaded, nullptr, &error)) << error;
      EXPECT_EQ(loaded->output_offset(), live.output_offset()) << ToString(scale) << outputs;
      EXPECT_EQ(loaded->output_scale(), live.output_scale()) << ToString(scale) << outputs;
      ExpectSamePredictions(live, *loaded);
    }
  }
}

TEST_F(ModelIoTest, SaveRejectsUnconditionedModelAndWrongNames) {
  LeveragedGP model(Kernel::SquaredExponential(1.0, 0.1, 0.01), LeveragedGP::Options());
  std::string error;
  EXPECT_FALSE(SaveModel(model, Meta(), Path("m.json"), &error));
  ASSERT_TRUE(model.Condition(inputs_, outputs_, leverage_, &error)) << error;
  ModelMetadata meta = Meta();
  meta.input_columns = {"only_one"};
  EXPECT_FALSE(SaveModel(model, meta, Path("m.json"), &error));
  EXPECT_NE(error.find("input column names"), std::string::npos) << error;
  EXPECT_FALSE(SaveModel(model, Meta(), Path("missing_dir/m.json"), &error));
  EXPECT_EQ(std::ifstream(Path("m.json")).good(), false);
}

TEST_F(ModelIoTest, RejectsOtherFormatAndVersion) {
  Json document = SavedDocument(Path("good.json"));
  Json other = document;
  other["format"] = "something-else";
  ExpectLoadError(other, "not a levgp model");
  Json version = document;
  version["format_version"] = 2;
  const std::string path = WriteText("broken.json", version.dump());
  std::unique_ptr<LeveragedGP> model;
  std::string error;
  EXPECT_FALSE(LoadModel(path, &model, nullptr, &error));
  EXPECT_EQ(error, path + ": format version 2 is not supported (this levgp reads 1)");
  ExpectLoadError(Json::array({1, 2}), "not a levgp model");
}

TEST_F(ModelIoTest, RejectsTruncatedAndCorruptJson) {
  SavedDocument(Path("good.json"));
  const std::string text = ReadText(Path("good.json"));
  const std::string truncated = WriteText("truncated.json", text.substr(0, text.size() / 2));
  ExpectLoadErrorOfFile(truncated, "at byte");
  std::string bad = text;
  bad.insert(1, "@");
  const std::string corrupt = WriteText("corrupt.json", bad);
  ExpectLoadErrorOfFile(corrupt, "corrupt or truncated JSON at byte");
  const std::string empty = WriteText("empty.json", "");
  ExpectLoadErrorOfFile(empty, "empty model file");
  ExpectLoadErrorOfFile(Path("does_not_exist.json"), "cannot open");
}

TEST_F(ModelIoTest, RejectsMissingAndMistypedFields) {
  const Json document = SavedDocument(Path("good.json"));
  Json no_kernel = document;
  no_kernel.erase("kernel");
  ExpectLoadError(no_kernel, "missing field 'kernel'");
  Json no_noise = document;
  no_noise["kernel"]["hyperparameters"].erase("w2");
  ExpectLoadError(no_noise, "missing field 'kernel.hyperparameters.w2'");
  Json no_leverage = document;
  no_leverage["training"].erase("leverage");
  ExpectLoadError(no_leverage, "missing field 'training.leverage'");
  Json string_value = document;
  string_value["kernel"]["hyperparameters"]["g2"] = "one";
  ExpectLoadError(string_value, "'kernel.hyperparameters.g2' is not a number");
  Json bad_type = document;
  bad_type["kernel"]["type"] = "matern32";  // the CLI's name, not the file's ("matern")
  ExpectLoadError(bad_type, "kernel.type");
  Json negative = document;
  negative["kernel"]["hyperparameters"]["l2"] = -1.0;
  ExpectLoadError(negative, "invalid kernel");
  Json bad_leverage = document;
  bad_leverage["training"]["leverage"][0] = 3.0;
  ExpectLoadError(bad_leverage, "cannot condition");
}

TEST_F(ModelIoTest, RejectsWrongSizes) {
  const Json document = SavedDocument(Path("good.json"));
  Json short_leverage = document;
  short_leverage["training"]["leverage"].erase(0);
  ExpectLoadError(short_leverage, "'training.leverage' has 39 entries, expected 40");
  Json short_row = document;
  short_row["training"]["inputs"][5].erase(0);
  ExpectLoadError(short_row, "'training.inputs[5]' has 1 entries, expected 2");
  Json fewer_rows = document;
  fewer_rows["training"]["outputs"].erase(0);
  ExpectLoadError(fewer_rows, "'training.outputs' has 39 rows, expected 40");
  Json names = document;
  names["output_columns"] = Json::array({"only"});
  ExpectLoadError(names, "'training.outputs[0]' has 2 entries, expected 1");
}

}  // namespace
}  // namespace levgp
