// Reading and writing the two CSV formats of the project (design.md "Output trajectory"):
//   trajectory   `frame,time_s,id,cx,cy,r,status,quality`  (cx, cy, r empty when lost)
//   ground truth `frame,id,cx,cy,r,visible`                 (or the 5-column annotation form)
//
// The parsers are meant to face any file a user hands the tools, and are fuzzed: they never
// crash, and a malformed file is reported as FILE:LINE:COLUMN so it can be fixed by hand.
#pragma once

#include <cstdio>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "sphere/types.hpp"

namespace sphere {

// A malformed CSV file. what() is "FILE:LINE:COLUMN: what was wrong; expected ...", with LINE
// and COLUMN 1-based (COLUMN is the character where the offending field starts).
class CsvError : public std::runtime_error {
 public:
  CsvError(const std::string& path, int line, int column, const std::string& message);
  const std::string& path() const { return path_; }
  int line() const { return line_; }
  int column() const { return column_; }

 private:
  std::string path_;
  int line_;
  int column_;
};

// Reads a ground-truth file. The header must be `frame,id,cx,cy,r,visible`, or the annotation
// form `frame,id,cx,cy,r` (visible is then 1). Throws CsvError for a malformed row, a bad header,
// a non-finite number, a negative r, visible outside 0..1 or a duplicate (frame, id); throws
// std::runtime_error naming the path when the file cannot be read. CRLF line ends, a UTF-8 BOM
// and blank lines are accepted.
std::vector<GroundTruthRow> ReadGroundTruthCsv(const std::string& path);

// Reads a trajectory file `frame,time_s,id,cx,cy,r,status,quality`. cx, cy and r may be empty
// only when status is `lost` (they are then 0). Throws like ReadGroundTruthCsv; a duplicate
// (frame, id) is an error here too, because the scorer could not tell which row to trust.
std::vector<TrajectoryRow> ReadTrajectoryCsv(const std::string& path);

// The same parsers on an in-memory text; `source_name` stands for the path in errors.
std::vector<GroundTruthRow> ParseGroundTruthCsv(std::string_view text,
                                                const std::string& source_name);
std::vector<TrajectoryRow> ParseTrajectoryCsv(std::string_view text,
                                              const std::string& source_name);

// Writes a ground-truth file with the 6-column header, 4 decimals for cx, cy, r and visible.
// Throws std::runtime_error naming the path when the file cannot be written.
void WriteGroundTruthCsv(const std::string& path, const std::vector<GroundTruthRow>& rows);

// Writes a whole trajectory at once through TrajectoryCsvWriter (for offline runs and the OpenCV
// peers, whose rows are scored exactly like ours).
void WriteTrajectoryCsv(const std::string& path, const std::vector<TrajectoryRow>& rows);

// Streams a trajectory as frames finish. The tracker calls Write() for each marker and then
// EndFrame(), which flushes to the OS, so an interrupted run keeps every finished frame.
// Fixed formatting: 6 decimals for time_s, 4 for cx, cy, r, 3 for quality; cx, cy, r are empty
// for a lost marker. Rows are formatted into a member buffer, so steady state does not allocate.
// Not thread-safe: one thread writes.
class TrajectoryCsvWriter {
 public:
  // Opens (truncates) `path` and writes the header. Throws std::runtime_error naming the path.
  explicit TrajectoryCsvWriter(const std::string& path);
  ~TrajectoryCsvWriter();
  TrajectoryCsvWriter(const TrajectoryCsvWriter&) = delete;
  TrajectoryCsvWriter& operator=(const TrajectoryCsvWriter&) = delete;

  // Appends one row to the current frame's buffer.
  void Write(const TrajectoryRow& row);
  // Writes and flushes the buffered rows. Throws std::runtime_error naming the path when the
  // write fails (disk full, file gone).
  void EndFrame();
  // EndFrame() then closes the file; further calls do nothing. The destructor closes too, but
  // cannot report an error, so call Close() when the result matters.
  void Close();

 private:
  std::string path_;
  std::FILE* file_ = nullptr;
  std::string buffer_;
};

}  // namespace sphere
