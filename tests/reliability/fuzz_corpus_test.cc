// Replays the fuzzers' checked-in seed corpora and every regression input (tests/fuzz/) through the
// readers in the ordinary (and the sanitizer) test run: each must be read or refused with a located
// message, never crash. scripts/fuzz.sh does the fuzzing itself.
#include <dirent.h>
#include <gtest/gtest.h>

#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "levgp/io/model_io.h"

namespace levgp {
namespace {

std::vector<std::string> Files(const std::string& directory) {
  std::vector<std::string> paths;
  if (DIR* dir = opendir(directory.c_str())) {
    while (dirent* entry = readdir(dir)) {
      const std::string name = entry->d_name;
      if (name != "." && name != ".." && name != ".gitkeep")
        paths.push_back(directory + "/" + name);
    }
    closedir(dir);
  }
  return paths;
}

std::string Read(const std::string& path) {
  std::ifstream stream(path, std::ios::binary);
  std::stringstream text;
  text << stream.rdbuf();
  return text.str();
}

std::vector<std::string> Inputs(const std::string& target) {
  std::vector<std::string> all =
      Files(std::string(LEVGP_SOURCE_DIR) + "/tests/fuzz/corpus/" + target);
  for (const std::string& p :
       Files(std::string(LEVGP_SOURCE_DIR) + "/tests/fuzz/regressions/" + target))
    all.push_back(p);
  return all;
}

TEST(FuzzCorpus, CsvInputsAreReadOrRefusedWithTheirPlace) {
  const std::vector<std::string> inputs = Inputs("csv");
  ASSERT_GE(inputs.size(), 5u);
  int accepted = 0;
  for (const std::string& path : inputs) {
    Table table;
    std::string error;
    if (ParseCsv(Read(path), "seed.csv", &table, &error)) {
      ++accepted;
      EXPECT_TRUE(table.values.allFinite()) << path;
      EXPECT_EQ(table.values.cols(), static_cast<long>(table.columns.size())) << path;
    } else {
      EXPECT_EQ(error.rfind("seed.csv:", 0), 0u) << path << ": " << error;
    }
  }
  EXPECT_GE(accepted, 2);
}

TEST(FuzzCorpus, ModelInputsLoadOrAreRefusedWithTheFileName) {
  const std::vector<std::string> inputs = Inputs("model");
  ASSERT_GE(inputs.size(), 2u);
  for (const std::string& path : inputs) {
    std::unique_ptr<LeveragedGP> model;
    std::string error;
    if (ParseModel(Read(path), "seed.json", &model, nullptr, &error)) {
      Prediction prediction;
      ASSERT_TRUE(model->Predict(model->inputs(), &prediction, &error)) << path << ": " << error;
      EXPECT_TRUE(prediction.mean.allFinite()) << path;
    } else {
      EXPECT_EQ(error.rfind("seed.json: ", 0), 0u) << path << ": " << error;
    }
  }
}

}  // namespace
}  // namespace levgp
