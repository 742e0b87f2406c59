#include "levgp/io/csv_parts.h"

#include <gtest/gtest.h>

#include <random>
#include <string>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

class CsvPartsTest : public testing_support::TempDirTest {
 protected:
  CsvPartsTest() : TempDirTest("levgp_csv_parts") {}

  // Every part count from 1 to 9 and a few larger ones agree with ReadCsv on `content`.
  void ExpectSameAsReadCsv(const std::string& content) {
    const std::string path = WriteText("data.csv", content);
    Table table;
    std::string whole_error;
    const bool whole = ReadCsv(path, &table, &whole_error);
    for (int parts : {1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 61}) {
      Eigen::MatrixXd values;
      std::string error;
      const bool ok = ReadCsvInParts(path, parts, &values, &error);
      ASSERT_EQ(ok, whole) << parts << " parts of\n" << content << "\n" << error << whole_error;
      if (ok) {
        EXPECT_EQ(values, table.values) << parts << " parts of\n" << content;
      } else {
        EXPECT_EQ(error, whole_error) << parts << " parts of\n" << content;
      }
    }
  }
};

TEST_F(CsvPartsTest, AcceptsWhatReadCsvAcceptsWithTheSameRows) {
  ExpectSameAsReadCsv("x,y\n1,2\n3,4\n5,6\n");
  ExpectSameAsReadCsv("x,y\n1,2\n3,4\n5,6");          // no final terminator
  ExpectSameAsReadCsv("x,y\r\n1,2\r\n3,4\r\n");       // CRLF
  ExpectSameAsReadCsv("\xEF\xBB\xBF\"a\",b\n1,2\n");  // byte-order mark, quoted name
  ExpectSameAsReadCsv("x,y\n1,2\n3,4\n\n  \n\n");     // blank lines at the end
  ExpectSameAsReadCsv("x\n1\n");
  ExpectSameAsReadCsv("x,y\n 1 , +2e-3\n-4.5,6\n");
}

TEST_F(CsvPartsTest, RefusesWhatReadCsvRefusesWithTheSameMessage) {
  ExpectSameAsReadCsv("");
  ExpectSameAsReadCsv("\n\n");
  ExpectSameAsReadCsv("\n1,2\n");                    // blank header before data
  ExpectSameAsReadCsv("x,y\n");                      // header only
  ExpectSameAsReadCsv("x,y\n\n\n");                  // header and blank lines
  ExpectSameAsReadCsv("1,2\n3,4\n");                 // numbers for a header
  ExpectSameAsReadCsv("x,x\n1,2\n");                 // duplicate name
  ExpectSameAsReadCsv("x,y\n1,2\n\n3,4\n");          // blank line inside
  ExpectSameAsReadCsv("x,y\n1,2\n3\n5,6\n");         // ragged row
  ExpectSameAsReadCsv("x,y\n1,2\n3,4\n5,six\n");     // not a number, last row
  ExpectSameAsReadCsv("x,y\n1,2\n\n3,4\n5,six\n");   // a blank line before a bad row
  ExpectSameAsReadCsv("x,y\n1,nan\n\n3,4\n");        // a bad row before a blank line
  ExpectSameAsReadCsv("x,y\n1,2\n3,4\n5,6\n7,inf");  // non-finite, no terminator
}

TEST_F(CsvPartsTest, LongRandomFilesAgreeWhereverTheErrorFalls) {
  std::mt19937 random(7);
  std::uniform_real_distribution<double> value(-1e3, 1e3);
  std::uniform_int_distribution<int> spaces(0, 40);
  for (int trial = 0; trial < 24; ++trial) {
    std::string content = "a, b ,c\n";
    const int rows = 50 + trial * 13;
    for (int r = 0; r < rows; ++r) {
      // Lines of very different lengths, so that part boundaries fall anywhere in them.
      content += std::to_string(value(random)) + std::string(spaces(random), ' ') + "," +
                 std::to_string(r) + "," + std::to_string(value(random)) +
                 (r % 3 == 0 ? "\r\n" : "\n");
    }
    if (trial % 4 == 1) {
      // A defect somewhere: a blank line, a ragged row or a word.
      const std::vector<std::string> defects = {"\n", "1,2\n", "1,two,3\n"};
      size_t at = content.size() * (trial + 3) / 40;
      at = content.find('\n', at) + 1;
      content.insert(at, defects[trial % 3]);
    }
    ExpectSameAsReadCsv(content);
  }
}

TEST_F(CsvPartsTest, ReportsAMissingFileAndABadPartNumber) {
  CsvPartReader reader;
  std::string error;
  EXPECT_FALSE(reader.Open(Path("missing.csv"), 0, 2, &error));
  EXPECT_NE(error.find("cannot open file"), std::string::npos) << error;
  const std::string path = WriteText("data.csv", "x\n1\n");
  EXPECT_FALSE(reader.Open(path, 2, 2, &error));
  EXPECT_TRUE(reader.Open(path, 1, 2, &error)) << error;
}

}  // namespace
}  // namespace levgp
