#include "levgp/io/dataset_io.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "support/temp_dir.h"

namespace levgp {
namespace {

class DatasetIoTest : public testing_support::TempDirTest {
 protected:
  DatasetIoTest() : TempDirTest("levgp_dataset_io") {}

  // Reads `content` and expects failure with an error starting with "PATH:LINE:COLUMN: " and
  // containing `fragment`.
  void ExpectError(const std::string& content, int line, int column, const std::string& fragment) {
    const std::string path = WriteText("bad.csv", content);
    Table table;
    std::string error;
    EXPECT_FALSE(ReadCsv(path, &table, &error)) << content;
    const std::string place =
        path + ":" + std::to_string(line) + ":" + std::to_string(column) + ": ";
    EXPECT_EQ(error.rfind(place, 0), 0u) << "error: " << error << "\nexpected place: " << place;
    EXPECT_NE(error.find(fragment), std::string::npos) << "error: " << error;
  }
};

TEST_F(DatasetIoTest, ReadsHeaderAndNumbers) {
  const std::string path = WriteText("ok.csv", "x1,x2,y\n1,2.5,-3\n4e-3, 5 ,+6\n");
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  EXPECT_EQ(table.path, path);
  EXPECT_EQ(table.columns, (std::vector<std::string>{"x1", "x2", "y"}));
  ASSERT_EQ(table.values.rows(), 2);
  ASSERT_EQ(table.values.cols(), 3);
  EXPECT_EQ(table.values(0, 1), 2.5);
  EXPECT_EQ(table.values(0, 2), -3.0);
  EXPECT_EQ(table.values(1, 0), 4e-3);
  EXPECT_EQ(table.values(1, 1), 5.0);
  EXPECT_EQ(table.values(1, 2), 6.0);
  EXPECT_EQ(table.ColumnIndex("y"), 2);
  EXPECT_EQ(table.ColumnIndex("z"), -1);
}

TEST_F(DatasetIoTest, AcceptsQuotedHeaderCrLfBomAndTrailingBlankLines) {
  const std::string path =
      WriteText("r.csv", "\xEF\xBB\xBF\"a\",\"b, c\"\r\n1,2\r\n3,4\r\n\r\n\n  \n");
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  EXPECT_EQ(table.columns, (std::vector<std::string>{"a", "b, c"}));
  ASSERT_EQ(table.values.rows(), 2);
  EXPECT_EQ(table.values(1, 1), 4.0);
}

TEST_F(DatasetIoTest, NoTrailingNewlineAndSingleRow) {
  const std::string path = WriteText("one.csv", "x,y\n0.5,1");
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  ASSERT_EQ(table.values.rows(), 1);
  EXPECT_EQ(table.values(0, 1), 1.0);
}

TEST_F(DatasetIoTest, EmptyFile) {
  ExpectError("", 1, 1, "empty file");
  ExpectError("\n\n", 1, 1, "empty file");
}

TEST_F(DatasetIoTest, MissingHeader) {
  ExpectError("1,2\n3,4\n", 1, 1, "missing header");
  ExpectError("\nx,y\n1,2\n", 1, 1, "missing header");
}

TEST_F(DatasetIoTest, RaggedRow) {
  ExpectError("x,y,z\n1,2,3\n4,5\n", 3, 3, "ragged row");
  ExpectError("x,y\n1,2\n3,4\n5,6,7\n", 4, 3, "ragged row");
}

TEST_F(DatasetIoTest, NonNumber) {
  ExpectError("x,y\n1,2\n3,abc\n", 3, 2, "not a number: 'abc'");
  ExpectError("x,y\n1,2x\n", 2, 2, "not a number");
  ExpectError("x,y\n1,\n", 2, 2, "empty field");
  ExpectError("x,y\nNA,1\n", 2, 1, "not a number: 'NA'");
  ExpectError("x,y\n\"1\",1\n", 2, 1, "not a number");
}

TEST_F(DatasetIoTest, NonFinite) {
  ExpectError("x,y\n1,nan\n", 2, 2, "non-finite value");
  ExpectError("x,y\n1,2\ninf,1\n", 3, 1, "non-finite value");
  ExpectError("x,y\n1,-Infinity\n", 2, 2, "non-finite value");
  ExpectError("x,y\n1,1e999\n", 2, 2, "non-finite value");
}

TEST_F(DatasetIoTest, DuplicateAndEmptyColumnNames) {
  ExpectError("x,y,\"x\"\n1,2,3\n", 1, 3, "duplicate column name 'x'");
  ExpectError("x,,y\n1,2,3\n", 1, 2, "empty column name");
}

TEST_F(DatasetIoTest, NoDataRows) { ExpectError("x,y\n\n", 2, 1, "no data rows"); }

TEST_F(DatasetIoTest, BlankLineInsideData) { ExpectError("x,y\n1,2\n\n3,4\n", 3, 1, "blank line"); }

TEST_F(DatasetIoTest, UnreadableFile) {
  Table table;
  std::string error;
  EXPECT_FALSE(ReadCsv(dir_ + "/missing.csv", &table, &error));
  EXPECT_NE(error.find("missing.csv: cannot open"), std::string::npos) << error;
}

TEST_F(DatasetIoTest, SelectColumnsInOrderWithRepeats) {
  const std::string path = WriteText("s.csv", "a,b,c\n1,2,3\n4,5,6\n");
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  Eigen::MatrixXd out;
  ASSERT_TRUE(SelectColumns(table, {"c", "a", "c"}, &out, &error)) << error;
  ASSERT_EQ(out.cols(), 3);
  EXPECT_EQ(out(1, 0), 6.0);
  EXPECT_EQ(out(1, 1), 4.0);
  EXPECT_EQ(out(1, 2), 6.0);
  EXPECT_FALSE(SelectColumns(table, {"a", "x3"}, &out, &error));
  EXPECT_EQ(error, path + ": no column 'x3' (columns: a, b, c)");
}

TEST_F(DatasetIoTest, LeverageRangeNamesTheFirstValueOutside) {
  const std::string path = WriteText("g.csv", "x,g\n1,-1\n2,1\n3,0.5\n4,1.5\n5,-2\n");
  Table table;
  std::string error;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  EXPECT_FALSE(CheckLeverageRange(table, "g", 2, &error));
  EXPECT_EQ(error, path + ":5:2: leverage 1.5 in column 'g' is outside [-1, 1]");
  // A part of the file whose rows start at line 40 names that line.
  EXPECT_FALSE(CheckLeverageRange(table, "g", 40, &error));
  EXPECT_EQ(error, path + ":43:2: leverage 1.5 in column 'g' is outside [-1, 1]");
  EXPECT_FALSE(CheckLeverageRange(table, "w", 2, &error));
  EXPECT_EQ(error, path + ": no column 'w' (columns: x, g)");
  table.values.conservativeResize(3, 2);  // the rows in [-1, 1], the bounds included
  EXPECT_TRUE(CheckLeverageRange(table, "g", 2, &error)) << error;
}

TEST(SplitListTest, SplitsAndTrims) {
  EXPECT_EQ(SplitList("x1,x2"), (std::vector<std::string>{"x1", "x2"}));
  EXPECT_EQ(SplitList(" x1 , x2,x3 "), (std::vector<std::string>{"x1", "x2", "x3"}));
  EXPECT_EQ(SplitList("y"), (std::vector<std::string>{"y"}));
  EXPECT_EQ(SplitList("a,,b"), (std::vector<std::string>{"a", "", "b"}));
  EXPECT_TRUE(SplitList("").empty());
  EXPECT_TRUE(SplitList("  ").empty());
}

TEST_F(DatasetIoTest, WriteCsvRoundTripsBitForBit) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd values(50, 3);
  for (Eigen::Index i = 0; i < values.size(); ++i) {
    values.data()[i] = normal(rng) * std::pow(10.0, static_cast<int>(i % 41) - 20);
  }
  values(0, 0) = std::numeric_limits<double>::min();
  values(1, 0) = std::numeric_limits<double>::denorm_min();
  values(2, 0) = std::numeric_limits<double>::max();
  values(3, 0) = -0.0;
  values(4, 0) = 0.1;
  values(5, 0) = 1.0 / 3.0;
  const std::string path = dir_ + "/out.csv";
  std::string error;
  ASSERT_TRUE(WriteCsv(path, {"a", "b,c", "d"}, values, &error)) << error;
  Table table;
  ASSERT_TRUE(ReadCsv(path, &table, &error)) << error;
  EXPECT_EQ(table.columns, (std::vector<std::string>{"a", "b,c", "d"}));
  ASSERT_EQ(table.values.rows(), values.rows());
  ASSERT_EQ(table.values.cols(), values.cols());
  for (Eigen::Index i = 0; i < values.size(); ++i) {
    EXPECT_EQ(table.values.data()[i], values.data()[i]) << "entry " << i;
  }
  // Only the target remains: no temporary files.
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"out.csv"}));
}

TEST_F(DatasetIoTest, WriteCsvRejectsBadShapesAndNonFinite) {
  std::string error;
  Eigen::MatrixXd values = Eigen::MatrixXd::Ones(2, 2);
  EXPECT_FALSE(WriteCsv(dir_ + "/x.csv", {"a"}, values, &error));
  values(1, 1) = std::nan("");
  EXPECT_FALSE(WriteCsv(dir_ + "/x.csv", {"a", "b"}, values, &error));
  EXPECT_NE(error.find("non-finite"), std::string::npos) << error;
  EXPECT_TRUE(ListDir().empty());
}

TEST_F(DatasetIoTest, AtomicWriteReplacesTarget) {
  const std::string path = WriteText("target.txt", "old content that is longer");
  std::string error;
  ASSERT_TRUE(WriteFileAtomically(path, "new", &error)) << error;
  std::ifstream stream(path);
  std::stringstream read;
  read << stream.rdbuf();
  EXPECT_EQ(read.str(), "new");
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"target.txt"}));
}

TEST_F(DatasetIoTest, AtomicWriteIntoMissingDirectoryFailsCleanly) {
  const std::string path = dir_ + "/no/such/dir/file.txt";
  std::string error;
  EXPECT_FALSE(WriteFileAtomically(path, "content", &error));
  EXPECT_NE(error.find(path), std::string::npos) << error;
  EXPECT_TRUE(ListDir().empty());
}

TEST_F(DatasetIoTest, AtomicWriteOverDirectoryRemovesTemporary) {
  // Renaming a file over a non-empty directory fails after the temporary was written.
  const std::string target = dir_ + "/occupied";
  ASSERT_EQ(mkdir(target.c_str(), 0755), 0);
  const std::string inner = target + "/keep";
  std::ofstream(inner) << "x";
  std::string error;
  EXPECT_FALSE(WriteFileAtomically(target, "content", &error));
  EXPECT_NE(error.find("rename"), std::string::npos) << error;
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"occupied"}));
  std::remove(inner.c_str());
  rmdir(target.c_str());
}

TEST(FormatDoubleTest, SeventeenDigits) {
  EXPECT_EQ(FormatDouble(0.1), "0.10000000000000001");
  EXPECT_EQ(FormatDouble(1.0), "1");
  EXPECT_EQ(std::stod(FormatDouble(1.0 / 3.0)), 1.0 / 3.0);
}

}  // namespace
}  // namespace levgp
