#include "sphere/trajectory_io.hpp"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>

namespace sphere {
namespace {

constexpr std::string_view kGroundTruthHeader = "frame,id,cx,cy,r,visible";
constexpr std::string_view kAnnotationHeader = "frame,id,cx,cy,r";
constexpr std::string_view kTrajectoryHeader = "frame,time_s,id,cx,cy,r,status,quality";

// Longest excerpt of an offending field quoted in an error, so a binary blob does not produce a
// megabyte-long message.
constexpr std::size_t kMaxQuotedChars = 40;

struct Field {
  std::string_view text;  // trimmed of spaces and tabs
  int column = 1;         // 1-based column of the field's first character (before trimming)
};

std::string Quote(std::string_view text) {
  std::string out = "'";
  for (char c : text.substr(0, kMaxQuotedChars)) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x20 || byte >= 0x7f) {
      static constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[byte >> 4];
      out += kHex[byte & 0xf];
    } else {
      out += c;
    }
  }
  if (text.size() > kMaxQuotedChars) out += "...";
  out += "'";
  return out;
}

std::string_view Trim(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) text.remove_suffix(1);
  return text;
}

// Splits one line into fields; `fields` is reused across lines.
void SplitFields(std::string_view line, std::vector<Field>* fields) {
  fields->clear();
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    const std::size_t end = comma == std::string_view::npos ? line.size() : comma;
    fields->push_back({Trim(line.substr(start, end - start)), static_cast<int>(start) + 1});
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
}

// Walks the lines of a text, tracking 1-based line numbers, dropping '\r' before '\n'.
class LineReader {
 public:
  explicit LineReader(std::string_view text) : text_(text) {
    constexpr std::string_view kBom = "\xEF\xBB\xBF";
    if (text_.substr(0, kBom.size()) == kBom) text_.remove_prefix(kBom.size());
  }
  bool Next(std::string_view* line) {
    if (pos_ >= text_.size()) return false;
    std::size_t end = text_.find('\n', pos_);
    if (end == std::string_view::npos) end = text_.size();
    *line = text_.substr(pos_, end - pos_);
    if (!line->empty() && line->back() == '\r') line->remove_suffix(1);
    pos_ = end + 1;
    ++line_number_;
    return true;
  }
  int line_number() const { return line_number_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  int line_number_ = 0;
};

bool IsBlank(std::string_view line) { return Trim(line).empty(); }

// Parses the fields of one file, throwing CsvError with the position of the offending field.
class FieldParser {
 public:
  explicit FieldParser(const std::string& source) : source_(source) {}

  void set_line(int line) { line_ = line; }

  [[noreturn]] void Fail(int column, const std::string& message) const {
    throw CsvError(source_, line_, column, message);
  }

  std::int64_t Frame(const Field& field) const {
    std::int64_t value = 0;
    if (!ParseInteger(field.text, &value) || value < 0) {
      Fail(field.column, "bad frame " + Quote(field.text) + "; expected an integer >= 0");
    }
    return value;
  }

  int Id(const Field& field) const {
    std::int64_t value = 0;
    if (!ParseInteger(field.text, &value) || value < 0 || value > std::numeric_limits<int>::max()) {
      Fail(field.column, "bad id " + Quote(field.text) + "; expected an integer in 0.." +
                             std::to_string(std::numeric_limits<int>::max()));
    }
    return static_cast<int>(value);
  }

  double Number(const Field& field, const char* name) const {
    double value = 0.0;
    const char* begin = field.text.data();
    const char* end = begin + field.text.size();
    const auto [ptr, ec] = std::from_chars(begin, end, value);
    if (field.text.empty() || ec != std::errc() || ptr != end) {
      Fail(field.column,
           std::string("bad ") + name + " " + Quote(field.text) + "; expected a number");
    }
    if (!std::isfinite(value)) {
      Fail(field.column,
           std::string("bad ") + name + " " + Quote(field.text) + "; expected a finite number");
    }
    return value;
  }

  double Radius(const Field& field) const {
    const double r = Number(field, "r");
    if (r < 0.0) Fail(field.column, "negative r " + Quote(field.text) + "; expected r >= 0");
    return r;
  }

  double Share(const Field& field, const char* name) const {
    const double value = Number(field, name);
    if (value < 0.0 || value > 1.0) {
      Fail(field.column,
           std::string(name) + " " + Quote(field.text) + " is out of range; expected 0..1");
    }
    return value;
  }

  void ExpectFieldCount(const std::vector<Field>& fields, std::size_t expected,
                        std::string_view header, std::string_view line) const {
    if (fields.size() == expected) return;
    const int column =
        fields.size() > expected ? fields[expected].column : static_cast<int>(line.size()) + 1;
    Fail(column, std::to_string(fields.size()) + " fields; expected " + std::to_string(expected) +
                     " (" + std::string(header) + ")");
  }

 private:
  static bool ParseInteger(std::string_view text, std::int64_t* value) {
    const char* begin = text.data();
    const char* end = begin + text.size();
    const auto [ptr, ec] = std::from_chars(begin, end, *value);
    return !text.empty() && ec == std::errc() && ptr == end;
  }

  const std::string& source_;
  int line_ = 0;
};

// Header comparison ignores spaces around names, so `frame, id, cx` is accepted.
bool HeaderMatches(const std::vector<Field>& fields, std::string_view header) {
  std::vector<Field> expected;
  SplitFields(header, &expected);
  if (expected.size() != fields.size()) return false;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    if (fields[i].text != expected[i].text) return false;
  }
  return true;
}

std::string ReadWholeFile(const std::string& path) {
  std::error_code ignored;
  // An ifstream opens a directory on Linux and reads nothing, which would look like an empty file.
  if (std::filesystem::is_directory(path, ignored)) {
    throw std::runtime_error(path + ": is a directory, not a CSV file");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open for reading");
  std::ostringstream content;
  content << in.rdbuf();
  if (in.bad()) throw std::runtime_error(path + ": read error");
  return content.str();
}

void AppendFixed(std::string* out, double value, int decimals) {
  char buffer[64];
  const auto result =
      std::to_chars(buffer, buffer + sizeof(buffer), value, std::chars_format::fixed, decimals);
  if (result.ec != std::errc()) {
    // Only astronomically large values do not fit; a lost marker's garbage must not stop a run.
    out->append("nan");
    return;
  }
  out->append(buffer, result.ptr);
}

void AppendInteger(std::string* out, std::int64_t value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  out->append(buffer, result.ptr);
}

}  // namespace

CsvError::CsvError(const std::string& path, int line, int column, const std::string& message)
    : std::runtime_error(path + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " +
                         message),
      path_(path),
      line_(line),
      column_(column) {}

std::vector<GroundTruthRow> ParseGroundTruthCsv(std::string_view text,
                                                const std::string& source_name) {
  LineReader reader(text);
  FieldParser parser(source_name);
  std::vector<Field> fields;
  std::string_view line;

  bool has_header = false;
  bool has_visible = true;
  while (reader.Next(&line)) {
    if (IsBlank(line)) continue;
    parser.set_line(reader.line_number());
    SplitFields(line, &fields);
    if (HeaderMatches(fields, kGroundTruthHeader)) {
      has_visible = true;
    } else if (HeaderMatches(fields, kAnnotationHeader)) {
      has_visible = false;
    } else {
      parser.Fail(1, "bad header " + Quote(line) + "; expected '" +
                         std::string(kGroundTruthHeader) + "' or '" +
                         std::string(kAnnotationHeader) + "'");
    }
    has_header = true;
    break;
  }
  if (!has_header) {
    parser.set_line(reader.line_number() + 1);
    parser.Fail(1, "empty file; expected the header '" + std::string(kGroundTruthHeader) + "'");
  }

  const std::size_t field_count = has_visible ? 6 : 5;
  const std::string_view header = has_visible ? kGroundTruthHeader : kAnnotationHeader;
  std::vector<GroundTruthRow> rows;
  std::set<std::pair<std::int64_t, int>> seen;
  while (reader.Next(&line)) {
    if (IsBlank(line)) continue;
    parser.set_line(reader.line_number());
    SplitFields(line, &fields);
    parser.ExpectFieldCount(fields, field_count, header, line);
    GroundTruthRow row;
    row.frame = parser.Frame(fields[0]);
    row.id = parser.Id(fields[1]);
    row.circle.cx = parser.Number(fields[2], "cx");
    row.circle.cy = parser.Number(fields[3], "cy");
    row.circle.r = parser.Radius(fields[4]);
    row.visible = has_visible ? parser.Share(fields[5], "visible") : 1.0;
    if (!seen.emplace(row.frame, row.id).second) {
      parser.Fail(fields[0].column, "duplicate row for frame " + std::to_string(row.frame) +
                                        " id " + std::to_string(row.id) +
                                        "; expected one row per (frame, id)");
    }
    rows.push_back(row);
  }
  return rows;
}

std::vector<TrajectoryRow> ParseTrajectoryCsv(std::string_view text,
                                              const std::string& source_name) {
  LineReader reader(text);
  FieldParser parser(source_name);
  std::vector<Field> fields;
  std::string_view line;

  bool has_header = false;
  while (reader.Next(&line)) {
    if (IsBlank(line)) continue;
    parser.set_line(reader.line_number());
    SplitFields(line, &fields);
    if (!HeaderMatches(fields, kTrajectoryHeader)) {
      parser.Fail(
          1, "bad header " + Quote(line) + "; expected '" + std::string(kTrajectoryHeader) + "'");
    }
    has_header = true;
    break;
  }
  if (!has_header) {
    parser.set_line(reader.line_number() + 1);
    parser.Fail(1, "empty file; expected the header '" + std::string(kTrajectoryHeader) + "'");
  }

  std::vector<TrajectoryRow> rows;
  std::set<std::pair<std::int64_t, int>> seen;
  while (reader.Next(&line)) {
    if (IsBlank(line)) continue;
    parser.set_line(reader.line_number());
    SplitFields(line, &fields);
    parser.ExpectFieldCount(fields, 8, kTrajectoryHeader, line);
    TrajectoryRow row;
    row.frame = parser.Frame(fields[0]);
    row.time_s = parser.Number(fields[1], "time_s");
    row.id = parser.Id(fields[2]);
    const std::optional<MarkerStatus> status = MarkerStatusFromString(fields[6].text);
    if (!status) {
      parser.Fail(fields[6].column,
                  "bad status " + Quote(fields[6].text) + "; expected measured, predicted or lost");
    }
    row.status = *status;
    const bool circle_empty =
        fields[3].text.empty() && fields[4].text.empty() && fields[5].text.empty();
    if (!(row.status == MarkerStatus::kLost && circle_empty)) {
      row.circle.cx = parser.Number(fields[3], "cx");
      row.circle.cy = parser.Number(fields[4], "cy");
      row.circle.r = parser.Radius(fields[5]);
    }
    row.quality = parser.Share(fields[7], "quality");
    if (!seen.emplace(row.frame, row.id).second) {
      parser.Fail(fields[0].column, "duplicate row for frame " + std::to_string(row.frame) +
                                        " id " + std::to_string(row.id) +
                                        "; expected one row per (frame, id)");
    }
    rows.push_back(row);
  }
  return rows;
}

std::vector<GroundTruthRow> ReadGroundTruthCsv(const std::string& path) {
  return ParseGroundTruthCsv(ReadWholeFile(path), path);
}

std::vector<TrajectoryRow> ReadTrajectoryCsv(const std::string& path) {
  return ParseTrajectoryCsv(ReadWholeFile(path), path);
}

void WriteGroundTruthCsv(const std::string& path, const std::vector<GroundTruthRow>& rows) {
  std::string text(kGroundTruthHeader);
  text += '\n';
  for (const GroundTruthRow& row : rows) {
    AppendInteger(&text, row.frame);
    text += ',';
    AppendInteger(&text, row.id);
    text += ',';
    AppendFixed(&text, row.circle.cx, 4);
    text += ',';
    AppendFixed(&text, row.circle.cy, 4);
    text += ',';
    AppendFixed(&text, row.circle.r, 4);
    text += ',';
    AppendFixed(&text, row.visible, 4);
    text += '\n';
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  out << text;
  out.flush();
  if (!out) throw std::runtime_error(path + ": write error");
}

void WriteTrajectoryCsv(const std::string& path, const std::vector<TrajectoryRow>& rows) {
  TrajectoryCsvWriter writer(path);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    writer.Write(rows[i]);
    if (i + 1 == rows.size() || rows[i + 1].frame != rows[i].frame) writer.EndFrame();
  }
  writer.Close();
}

TrajectoryCsvWriter::TrajectoryCsvWriter(const std::string& path) : path_(path) {
  file_ = std::fopen(path.c_str(), "wb");
  if (file_ == nullptr) throw std::runtime_error(path + ": cannot open for writing");
  // Room for a frame of a few dozen markers, so steady state does not grow the buffer.
  buffer_.reserve(4096);
  buffer_.append(kTrajectoryHeader);
  buffer_ += '\n';
  EndFrame();
}

TrajectoryCsvWriter::~TrajectoryCsvWriter() {
  if (file_ == nullptr) return;
  // A destructor cannot throw; whatever could be written is written.
  if (!buffer_.empty()) std::fwrite(buffer_.data(), 1, buffer_.size(), file_);
  std::fclose(file_);
}

void TrajectoryCsvWriter::Write(const TrajectoryRow& row) {
  AppendInteger(&buffer_, row.frame);
  buffer_ += ',';
  AppendFixed(&buffer_, row.time_s, 6);
  buffer_ += ',';
  AppendInteger(&buffer_, row.id);
  buffer_ += ',';
  if (row.status != MarkerStatus::kLost) {
    AppendFixed(&buffer_, row.circle.cx, 4);
    buffer_ += ',';
    AppendFixed(&buffer_, row.circle.cy, 4);
    buffer_ += ',';
    AppendFixed(&buffer_, row.circle.r, 4);
    buffer_ += ',';
  } else {
    buffer_ += ",,,";
  }
  buffer_ += ToString(row.status);
  buffer_ += ',';
  AppendFixed(&buffer_, row.quality, 3);
  buffer_ += '\n';
}

void TrajectoryCsvWriter::EndFrame() {
  if (file_ == nullptr) return;
  const std::size_t written = std::fwrite(buffer_.data(), 1, buffer_.size(), file_);
  const bool ok = written == buffer_.size() && std::fflush(file_) == 0;
  buffer_.clear();
  if (!ok) throw std::runtime_error(path_ + ": write error");
}

void TrajectoryCsvWriter::Close() {
  if (file_ == nullptr) return;
  EndFrame();
  const int status = std::fclose(file_);
  file_ = nullptr;
  if (status != 0) throw std::runtime_error(path_ + ": error while closing");
}

}  // namespace sphere
