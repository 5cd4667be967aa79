#include "sphere/trajectory_io.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

namespace sphere {
namespace {

constexpr double kWrittenPrecisionPx = 0.5e-4;  // 4 decimals for cx, cy, r
constexpr double kTimePrecisionS = 0.5e-6;      // 6 decimals for time_s
constexpr double kQualityPrecision = 0.5e-3;    // 3 decimals for quality

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("sphere_trajectory_io_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Returns the CsvError a parse throws (fails the test if none is thrown).
template <typename Parse>
CsvError ExpectCsvError(Parse parse) {
  try {
    parse();
  } catch (const CsvError& error) {
    return error;
  }
  ADD_FAILURE() << "no CsvError thrown";
  return CsvError("", 0, 0, "");
}

TEST(GroundTruthCsvTest, ParsesSixColumnForm) {
  const auto rows = ParseGroundTruthCsv(
      "frame,id,cx,cy,r,visible\n0,1,10.5,20.25,12,1\n1,1,11,21,12.5,0.4\n", "gt.csv");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].frame, 0);
  EXPECT_EQ(rows[0].id, 1);
  EXPECT_DOUBLE_EQ(rows[0].circle.cx, 10.5);
  EXPECT_DOUBLE_EQ(rows[0].circle.cy, 20.25);
  EXPECT_DOUBLE_EQ(rows[0].circle.r, 12.0);
  EXPECT_DOUBLE_EQ(rows[1].visible, 0.4);
}

TEST(GroundTruthCsvTest, AnnotationFormMeansFullyVisible) {
  const auto rows = ParseGroundTruthCsv("frame,id,cx,cy,r\n3,0,1,2,3\n", "ann.csv");
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_DOUBLE_EQ(rows[0].visible, 1.0);
}

TEST(GroundTruthCsvTest, AcceptsCrlfBomSpacesAndTrailingBlankLines) {
  const auto rows = ParseGroundTruthCsv(
      "\xEF\xBB\xBF"
      "frame, id, cx, cy, r, visible\r\n0,0, 1.5 ,2,3,1\r\n\r\n\n",
      "crlf.csv");
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_DOUBLE_EQ(rows[0].circle.cx, 1.5);
}

TEST(GroundTruthCsvTest, HeaderOnlyIsEmpty) {
  EXPECT_TRUE(ParseGroundTruthCsv("frame,id,cx,cy,r,visible\n", "x").empty());
}

TEST(GroundTruthCsvTest, ErrorsNameFileLineAndColumn) {
  const CsvError error = ExpectCsvError([] {
    ParseGroundTruthCsv("frame,id,cx,cy,r,visible\n0,0,1,2,3,1\n1,0,abc,2,3,1\n", "gt.csv");
  });
  EXPECT_EQ(error.path(), "gt.csv");
  EXPECT_EQ(error.line(), 3);
  EXPECT_EQ(error.column(), 5);
  EXPECT_EQ(std::string(error.what()).rfind("gt.csv:3:5: bad cx 'abc'; expected", 0), 0u)
      << error.what();
}

TEST(GroundTruthCsvTest, RejectsEachKindOfMalformedRow) {
  struct Case {
    const char* text;
    int line;
    int column;
    const char* message_part;
  };
  const Case cases[] = {
      {"frame,id,x,y,r,visible\n", 1, 1, "bad header"},
      {"", 1, 1, "empty file"},
      {"\r\n\n", 3, 1, "empty file"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,3\n", 2, 10, "5 fields; expected 6"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,3,1,7\n", 2, 13, "7 fields"},
      {"frame,id,cx,cy,r,visible\n0,0,nan,2,3,1\n", 2, 5, "finite"},
      {"frame,id,cx,cy,r,visible\n0,0,1,inf,3,1\n", 2, 7, "finite"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,-3,1\n", 2, 9, "negative r"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,3,1.5\n", 2, 11, "expected 0..1"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,3,-0.1\n", 2, 11, "expected 0..1"},
      {"frame,id,cx,cy,r,visible\n0,0,1,2,3,1\n0,0,1,2,3,1\n", 3, 1, "duplicate"},
      {"frame,id,cx,cy,r,visible\n-1,0,1,2,3,1\n", 2, 1, "bad frame"},
      {"frame,id,cx,cy,r,visible\n0,1.5,1,2,3,1\n", 2, 3, "bad id"},
      {"frame,id,cx,cy,r,visible\n0,0,,2,3,1\n", 2, 5, "bad cx"},
      {"frame,id,cx,cy,r,visible\n0,0,1e999,2,3,1\n", 2, 5, "bad cx"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.text);
    const CsvError error = ExpectCsvError([&] { ParseGroundTruthCsv(c.text, "f.csv"); });
    EXPECT_EQ(error.line(), c.line);
    EXPECT_EQ(error.column(), c.column);
    EXPECT_NE(std::string(error.what()).find(c.message_part), std::string::npos) << error.what();
  }
}

TEST(GroundTruthCsvTest, WriteThenReadRoundTrips) {
  const std::vector<GroundTruthRow> rows = {{0, 2, {100.12344, 50.5, 12.25}, 1.0},
                                            {1, 2, {101.0, 51.0, 12.0}, 0.25}};
  const std::string path = TempPath("gt.csv");
  WriteGroundTruthCsv(path, rows);
  const auto read = ReadGroundTruthCsv(path);
  std::remove(path.c_str());
  ASSERT_EQ(read.size(), rows.size());
  for (std::size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(read[i].frame, rows[i].frame);
    EXPECT_EQ(read[i].id, rows[i].id);
    EXPECT_NEAR(read[i].circle.cx, rows[i].circle.cx, kWrittenPrecisionPx);
    EXPECT_NEAR(read[i].circle.cy, rows[i].circle.cy, kWrittenPrecisionPx);
    EXPECT_NEAR(read[i].circle.r, rows[i].circle.r, kWrittenPrecisionPx);
    EXPECT_NEAR(read[i].visible, rows[i].visible, kWrittenPrecisionPx);
  }
}

TEST(GroundTruthCsvTest, UnreadableFileNamesThePath) {
  try {
    ReadGroundTruthCsv("/nonexistent/dir/gt.csv");
    FAIL() << "no exception";
  } catch (const CsvError&) {
    FAIL() << "an unreadable file is not a malformed one";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/dir/gt.csv"), std::string::npos);
  }
}

TEST(GroundTruthCsvTest, ADirectoryIsNotAnEmptyFile) {
  try {
    ReadGroundTruthCsv(std::filesystem::temp_directory_path().string());
    FAIL() << "no exception";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("is a directory"), std::string::npos);
  }
}

TEST(GroundTruthCsvTest, ReadsTheRealAnnotationFileWhenPresent) {
  const std::string path = std::string(SPHERE_REAL_DATA_DIR) + "/av1/gt.csv";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " absent";
  const auto rows = ReadGroundTruthCsv(path);
  EXPECT_FALSE(rows.empty());
  for (const auto& row : rows) EXPECT_GT(row.circle.r, 0.0);
}

TEST(TrajectoryCsvTest, ParsesAllStatusesAndEmptyLostCircle) {
  const auto rows = ParseTrajectoryCsv(
      "frame,time_s,id,cx,cy,r,status,quality\n"
      "0,0.000000,0,10.0000,20.0000,5.0000,measured,0.900\n"
      "1,0.004167,0,11.0000,21.0000,5.0000,predicted,0.000\n"
      "2,0.008333,0,,,,lost,0.000\n",
      "traj.csv");
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].status, MarkerStatus::kMeasured);
  EXPECT_DOUBLE_EQ(rows[0].quality, 0.9);
  EXPECT_EQ(rows[1].status, MarkerStatus::kPredicted);
  EXPECT_DOUBLE_EQ(rows[1].time_s, 0.004167);
  EXPECT_EQ(rows[2].status, MarkerStatus::kLost);
}

TEST(TrajectoryCsvTest, RejectsMalformedRows) {
  struct Case {
    const char* row;
    int column;
    const char* message_part;
  };
  const Case cases[] = {
      {"0,0,0,,,,measured,0.5", 7, "bad cx"},
      {"0,0,0,1,2,3,found,0.5", 13, "bad status"},
      {"0,0,0,1,2,3,measured,2", 22, "expected 0..1"},
      {"0,x,0,1,2,3,measured,0.5", 3, "bad time_s"},
      {"0,0,0,1,2,3,measured", 21, "7 fields; expected 8"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.row);
    const std::string text = std::string("frame,time_s,id,cx,cy,r,status,quality\n") + c.row;
    const CsvError error = ExpectCsvError([&] { ParseTrajectoryCsv(text, "t.csv"); });
    EXPECT_EQ(error.line(), 2);
    EXPECT_EQ(error.column(), c.column);
    EXPECT_NE(std::string(error.what()).find(c.message_part), std::string::npos) << error.what();
  }
  EXPECT_THROW(ParseTrajectoryCsv("frame,id,cx,cy,r,visible\n", "t.csv"), CsvError);
}

TEST(TrajectoryCsvTest, WriterUsesFixedFormattingAndFlushesEachFrame) {
  const std::string path = TempPath("traj.csv");
  {
    TrajectoryCsvWriter writer(path);
    writer.Write({0, 0.0, 3, {10.123456, 20.5, 7.25}, MarkerStatus::kMeasured, 0.87654});
    writer.Write({0, 0.0, 4, {1, 2, 3}, MarkerStatus::kLost, 0.0});
    writer.EndFrame();
    // Flushed: visible to a reader before Close(), as after an interrupted run.
    EXPECT_EQ(ReadText(path),
              "frame,time_s,id,cx,cy,r,status,quality\n"
              "0,0.000000,3,10.1235,20.5000,7.2500,measured,0.877\n"
              "0,0.000000,4,,,,lost,0.000\n");
    writer.Write({1, 1.0 / 240.0, 3, {11, 21, 7}, MarkerStatus::kPredicted, 0.0});
    writer.Close();
  }
  const auto rows = ReadTrajectoryCsv(path);
  std::remove(path.c_str());
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_NEAR(rows[0].circle.cx, 10.123456, kWrittenPrecisionPx);
  EXPECT_NEAR(rows[0].quality, 0.87654, kQualityPrecision);
  EXPECT_NEAR(rows[2].time_s, 1.0 / 240.0, kTimePrecisionS);
  EXPECT_EQ(rows[2].status, MarkerStatus::kPredicted);
}

TEST(TrajectoryCsvTest, WriterThrowsNamingAnUnwritablePath) {
  try {
    TrajectoryCsvWriter writer("/nonexistent/dir/t.csv");
    FAIL() << "no exception";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/dir/t.csv"), std::string::npos);
  }
}

// A poor man's fuzzer in the unit suite: random mutations of valid files must either parse or
// throw CsvError, never crash or throw anything else. (The libFuzzer target goes further.)
TEST(CsvRobustnessTest, RandomMutationsNeverCrash) {
  constexpr int kMutations = 3000;
  const std::string gt = "frame,id,cx,cy,r,visible\r\n0,0,1.5,2,3,1\n1,0,2,3,4,0.5\n";
  const std::string traj =
      "frame,time_s,id,cx,cy,r,status,quality\n0,0,0,1,2,3,measured,0.5\n1,0.1,0,,,,lost,0\n";
  const std::string alphabet = ",\n\r.-+e0123456789 nanifxlost\xff";
  std::mt19937 rng(1234);
  for (int i = 0; i < kMutations; ++i) {
    std::string text = (i % 2 == 0) ? gt : traj;
    const int edits = 1 + static_cast<int>(rng() % 6);
    for (int e = 0; e < edits; ++e) {
      const std::size_t pos = rng() % (text.size() + 1);
      switch (rng() % 3) {
        case 0:
          text.insert(pos, 1, alphabet[rng() % alphabet.size()]);
          break;
        case 1:
          if (pos < text.size()) text.erase(pos, 1);
          break;
        default:
          if (pos < text.size()) text[pos] = alphabet[rng() % alphabet.size()];
      }
    }
    try {
      if (i % 2 == 0) {
        ParseGroundTruthCsv(text, "fuzz");
      } else {
        ParseTrajectoryCsv(text, "fuzz");
      }
    } catch (const CsvError&) {
    }
  }
}

}  // namespace
}  // namespace sphere
