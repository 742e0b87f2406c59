// Test support: a fixture that gives every test its own empty directory under /tmp, removed after
// the test, with the small file helpers the I/O and CLI tests share.
#ifndef LEVGP_TESTS_SUPPORT_TEMP_DIR_H_
#define LEVGP_TESTS_SUPPORT_TEMP_DIR_H_

#include <dirent.h>
#include <gtest/gtest.h>
#include <stdlib.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace levgp {
namespace testing_support {

class TempDirTest : public ::testing::Test {
 protected:
  /// The directory is /tmp/<prefix>_XXXXXX.
  explicit TempDirTest(std::string prefix) : prefix_(std::move(prefix)) {}

  void SetUp() override {
    std::string pattern = "/tmp/" + prefix_ + "_XXXXXX";
    ASSERT_NE(mkdtemp(pattern.data()), nullptr);
    dir_ = pattern;
  }
  void TearDown() override {
    if (!dir_.empty()) std::system(("rm -rf '" + dir_ + "'").c_str());
  }

  std::string Path(const std::string& name) const { return dir_ + "/" + name; }

  /// Writes `text` byte for byte to Path(name) and returns that path.
  std::string WriteText(const std::string& name, const std::string& text) const {
    const std::string path = Path(name);
    std::ofstream(path, std::ios::binary) << text;
    return path;
  }

  static std::string ReadText(const std::string& path) {
    std::ifstream stream(path, std::ios::binary);
    std::stringstream text;
    text << stream.rdbuf();
    return text.str();
  }

  /// Sorted entry names of `directory` without "." and ".." (empty if it cannot be opened).
  static std::vector<std::string> ListDir(const std::string& directory) {
    std::vector<std::string> names;
    DIR* dir = opendir(directory.c_str());
    if (dir == nullptr) return names;
    while (dirent* entry = readdir(dir)) {
      const std::string name = entry->d_name;
      if (name != "." && name != "..") names.push_back(name);
    }
    closedir(dir);
    std::sort(names.begin(), names.end());
    return names;
  }
  std::vector<std::string> ListDir() const { return ListDir(dir_); }

  std::string dir_;

 private:
  std::string prefix_;
};

}  // namespace testing_support
}  // namespace levgp

#endif  // LEVGP_TESTS_SUPPORT_TEMP_DIR_H_
