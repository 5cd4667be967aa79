#include "sphere/metrics.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <type_traits>
#include <utility>

namespace sphere {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kPrecisionCurveMaxPx = 50;
constexpr int kSuccessCurveSteps = 20;  // 0, 0.05, ..., 1
// Cost of a pair the gate forbids: far above any real distance, yet finite so the assignment
// arithmetic stays exact.
constexpr double kForbiddenCost = 1e12;

std::string FormatNumber(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

// Minimum-cost assignment of rows to distinct columns, by the shortest-augmenting-path form of
// the Hungarian method (Kuhn 1955; potentials as in Jonker & Volgenant 1987). Returns the column
// of each row; when there are more rows than columns, some rows get -1.
std::vector<int> SolveAssignment(const std::vector<std::vector<double>>& cost) {
  const int rows = static_cast<int>(cost.size());
  const int cols = rows == 0 ? 0 : static_cast<int>(cost[0].size());
  if (rows == 0 || cols == 0) return std::vector<int>(rows, -1);
  if (rows > cols) {
    std::vector<std::vector<double>> transposed(cols, std::vector<double>(rows));
    for (int i = 0; i < rows; ++i) {
      for (int j = 0; j < cols; ++j) transposed[j][i] = cost[i][j];
    }
    const std::vector<int> row_of_col = SolveAssignment(transposed);
    std::vector<int> col_of_row(rows, -1);
    for (int j = 0; j < cols; ++j) {
      if (row_of_col[j] >= 0) col_of_row[row_of_col[j]] = j;
    }
    return col_of_row;
  }
  // 1-based potentials u (rows), v (columns); owner[j] = row holding column j (0 = free).
  const double kInfinity = std::numeric_limits<double>::infinity();
  std::vector<double> u(rows + 1, 0.0), v(cols + 1, 0.0);
  std::vector<int> owner(cols + 1, 0), previous(cols + 1, 0);
  for (int row = 1; row <= rows; ++row) {
    owner[0] = row;
    int col = 0;
    std::vector<double> slack(cols + 1, kInfinity);
    std::vector<bool> visited(cols + 1, false);
    do {
      visited[col] = true;
      const int current_row = owner[col];
      double delta = kInfinity;
      int next_col = 0;
      for (int j = 1; j <= cols; ++j) {
        if (visited[j]) continue;
        const double reduced = cost[current_row - 1][j - 1] - u[current_row] - v[j];
        if (reduced < slack[j]) {
          slack[j] = reduced;
          previous[j] = col;
        }
        if (slack[j] < delta) {
          delta = slack[j];
          next_col = j;
        }
      }
      for (int j = 0; j <= cols; ++j) {
        if (visited[j]) {
          u[owner[j]] += delta;
          v[j] -= delta;
        } else {
          slack[j] -= delta;
        }
      }
      col = next_col;
    } while (owner[col] != 0);
    do {
      const int prior = previous[col];
      owner[col] = owner[prior];
      col = prior;
    } while (col != 0);
  }
  std::vector<int> col_of_row(rows, -1);
  for (int j = 1; j <= cols; ++j) {
    if (owner[j] > 0) col_of_row[owner[j] - 1] = j - 1;
  }
  return col_of_row;
}

double CentreDistance(const Circle& a, const Circle& b) {
  return std::hypot(a.cx - b.cx, a.cy - b.cy);
}

// IoU of the OTB boxes of two circles: squares of side 2r centred on them.
double BoxIou(const Circle& a, const Circle& b) {
  const double overlap_x = std::min(a.cx + a.r, b.cx + b.r) - std::max(a.cx - a.r, b.cx - b.r);
  const double overlap_y = std::min(a.cy + a.r, b.cy + b.r) - std::max(a.cy - a.r, b.cy - b.r);
  if (overlap_x <= 0.0 || overlap_y <= 0.0) return 0.0;
  const double intersection = overlap_x * overlap_y;
  const double union_area = 4.0 * a.r * a.r + 4.0 * b.r * b.r - intersection;
  if (union_area <= 0.0) return 0.0;
  // Rounding in the overlap can push identical boxes a hair above 1, which would make a perfect
  // tracker pass the IoU > 1 threshold.
  return std::min(1.0, intersection / union_area);
}

// Linear interpolation between order statistics (numpy's default), on a sorted vector.
double Percentile(const std::vector<double>& sorted, double share) {
  if (sorted.empty()) return kNaN;
  const double position = share * static_cast<double>(sorted.size() - 1);
  const auto lower = static_cast<std::size_t>(std::floor(position));
  const std::size_t upper = std::min(lower + 1, sorted.size() - 1);
  const double weight = position - static_cast<double>(lower);
  return sorted[lower] + weight * (sorted[upper] - sorted[lower]);
}

// One scored (marker, frame).
struct Sample {
  bool has_output = false;
  bool tracked = false;  // has an output within the true radius
  double error_px = 0.0;
  double radius_error_px = 0.0;
  double iou = 0.0;
};

void FillFromSamples(const std::vector<Sample>& samples, const EvaluationOptions& options,
                     TrackingScores* scores) {
  const std::size_t n = samples.size();
  scores->frames_scored = static_cast<int>(n);
  auto share = [n](std::size_t count) {
    return n == 0 ? 0.0 : static_cast<double>(count) / static_cast<double>(n);
  };
  auto precision_at = [&](double threshold_px) {
    const auto hits = std::count_if(samples.begin(), samples.end(), [&](const Sample& s) {
      return s.has_output && s.error_px <= threshold_px;
    });
    return share(static_cast<std::size_t>(hits));
  };

  std::vector<double> errors, radius_errors;
  std::size_t lost = 0;
  for (const Sample& s : samples) {
    if (!s.tracked) ++lost;
    if (!s.has_output) continue;
    errors.push_back(s.error_px);
    radius_errors.push_back(s.radius_error_px);
  }
  std::sort(errors.begin(), errors.end());
  std::sort(radius_errors.begin(), radius_errors.end());
  scores->frames_output = static_cast<int>(errors.size());
  scores->lost_share = share(lost);
  scores->median_error_px = Percentile(errors, 0.5);
  scores->p95_error_px = Percentile(errors, 0.95);
  scores->median_radius_error_px = Percentile(radius_errors, 0.5);

  scores->precision_at_1px = precision_at(1.0);
  scores->precision_at_2px = precision_at(2.0);
  scores->precision_at_5px = precision_at(5.0);
  scores->precision_at_thresholds.clear();
  for (double threshold : options.precision_thresholds_px) {
    scores->precision_at_thresholds.push_back(precision_at(threshold));
  }
  scores->precision_curve.clear();
  for (double threshold : PrecisionCurveThresholdsPx()) {
    scores->precision_curve.push_back(precision_at(threshold));
  }
  scores->success_curve.clear();
  for (double threshold : SuccessCurveThresholds()) {
    const auto hits = std::count_if(samples.begin(), samples.end(),
                                    [&](const Sample& s) { return s.iou > threshold; });
    scores->success_curve.push_back(share(static_cast<std::size_t>(hits)));
  }
  double sum = 0.0;
  for (double value : scores->success_curve) sum += value;
  scores->success_auc = sum / static_cast<double>(scores->success_curve.size());
}

void FinishGhostRate(TrackingScores* scores) {
  scores->ghost_rate =
      scores->frames_invisible == 0
          ? 0.0
          : static_cast<double>(scores->ghosts) / static_cast<double>(scores->frames_invisible);
}

using GroundTruthTrack = std::map<std::int64_t, const GroundTruthRow*>;
using OutputTrack = std::map<std::int64_t, const TrajectoryRow*>;

// The output row of a track on a frame, or nullptr when it has none or it is lost.
const TrajectoryRow* OutputAt(const OutputTrack& track, std::int64_t frame) {
  const auto it = track.find(frame);
  if (it == track.end() || it->second->status == MarkerStatus::kLost) return nullptr;
  return it->second;
}

// ---- JSON ----------------------------------------------------------------------------------

class JsonWriter {
 public:
  void BeginObject() {
    Separate();
    out_ += '{';
    first_ = true;
  }
  void EndObject() {
    out_ += '}';
    first_ = false;
  }
  void BeginArray() {
    Separate();
    out_ += '[';
    first_ = true;
  }
  void EndArray() {
    out_ += ']';
    first_ = false;
  }
  void Key(std::string_view key) {
    Separate();
    String(key);
    out_ += ':';
    first_ = true;  // the value follows without a comma
  }
  void Value(double value) {
    Separate();
    if (!std::isfinite(value)) {
      out_ += "null";
      return;
    }
    char buffer[32];
    const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
    out_.append(buffer, result.ptr);
  }
  void Value(int value) {
    Separate();
    out_ += std::to_string(value);
  }
  void Value(std::string_view text) {
    Separate();
    String(text);
  }
  void Values(const std::vector<double>& values) {
    BeginArray();
    for (double value : values) Value(value);
    EndArray();
  }
  template <typename T>
  void Field(std::string_view key, const T& value) {
    Key(key);
    if constexpr (std::is_same_v<T, std::vector<double>>) {
      Values(value);
    } else {
      Value(value);
    }
  }
  const std::string& str() const { return out_; }

 private:
  void Separate() {
    if (!first_) out_ += ',';
    first_ = false;
  }
  void String(std::string_view text) {
    out_ += '"';
    for (char c : text) {
      const auto byte = static_cast<unsigned char>(c);
      if (c == '"' || c == '\\') {
        out_ += '\\';
        out_ += c;
      } else if (byte < 0x20) {
        char escape[8];
        std::snprintf(escape, sizeof(escape), "\\u%04x", byte);
        out_ += escape;
      } else {
        out_ += c;
      }
    }
    out_ += '"';
  }

  std::string out_;
  bool first_ = true;
};

void WriteScores(const TrackingScores& s, JsonWriter* json) {
  json->Field("frames_scored", s.frames_scored);
  json->Field("frames_output", s.frames_output);
  json->Field("precision_at_1px", s.precision_at_1px);
  json->Field("precision_at_2px", s.precision_at_2px);
  json->Field("precision_at_5px", s.precision_at_5px);
  json->Field("precision_at_thresholds", s.precision_at_thresholds);
  json->Field("lost_share", s.lost_share);
  json->Field("failure_events", s.failure_events);
  json->Field("median_error_px", s.median_error_px);
  json->Field("p95_error_px", s.p95_error_px);
  json->Field("median_radius_error_px", s.median_radius_error_px);
  json->Field("success_auc", s.success_auc);
  json->Field("identity_switches", s.identity_switches);
  json->Field("ghosts", s.ghosts);
  json->Field("frames_invisible", s.frames_invisible);
  json->Field("ghost_rate", s.ghost_rate);
  json->Field("precision_curve", s.precision_curve);
  json->Field("success_curve", s.success_curve);
}

// ---- tables ---------------------------------------------------------------------------------

struct Column {
  const char* header;
  std::string (*format)(const SequenceMetrics&);
};

std::string Fixed(double value, int decimals) {
  if (!std::isfinite(value)) return "-";
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.*f", decimals, value);
  return buffer;
}

const std::vector<Column>& TableColumns() {
  static const std::vector<Column> columns = {
      {"markers", [](const SequenceMetrics& m) { return std::to_string(m.markers.size()); }},
      {"scored", [](const SequenceMetrics& m) { return std::to_string(m.frames_scored); }},
      {"P@1px", [](const SequenceMetrics& m) { return Fixed(m.precision_at_1px, 3); }},
      {"P@2px", [](const SequenceMetrics& m) { return Fixed(m.precision_at_2px, 3); }},
      {"P@5px", [](const SequenceMetrics& m) { return Fixed(m.precision_at_5px, 3); }},
      {"AUC", [](const SequenceMetrics& m) { return Fixed(m.success_auc, 3); }},
      {"lost%", [](const SequenceMetrics& m) { return Fixed(100.0 * m.lost_share, 1); }},
      {"fail", [](const SequenceMetrics& m) { return std::to_string(m.failure_events); }},
      {"med_px", [](const SequenceMetrics& m) { return Fixed(m.median_error_px, 3); }},
      {"p95_px", [](const SequenceMetrics& m) { return Fixed(m.p95_error_px, 3); }},
      {"rad_px", [](const SequenceMetrics& m) { return Fixed(m.median_radius_error_px, 3); }},
      {"idsw", [](const SequenceMetrics& m) { return std::to_string(m.identity_switches); }},
      {"ghost%", [](const SequenceMetrics& m) { return Fixed(100.0 * m.ghost_rate, 1); }},
      {"spurious", [](const SequenceMetrics& m) { return std::to_string(m.spurious_outputs); }},
  };
  return columns;
}

std::string RunName(const SequenceMetrics& run, std::size_t index) {
  return run.name.empty() ? "run" + std::to_string(index + 1) : run.name;
}

}  // namespace

void EvaluationOptions::Validate() const {
  for (std::size_t i = 0; i < precision_thresholds_px.size(); ++i) {
    const double threshold = precision_thresholds_px[i];
    if (!std::isfinite(threshold) || threshold < 0.0) {
      throw std::invalid_argument("EvaluationOptions::precision_thresholds_px[" +
                                  std::to_string(i) + "] is " + FormatNumber(threshold) +
                                  "; it must be a finite number >= 0 px.");
    }
  }
  if (!(min_visible > 0.0 && min_visible <= 1.0)) {
    throw std::invalid_argument("EvaluationOptions::min_visible is " + FormatNumber(min_visible) +
                                "; it must be in (0, 1].");
  }
  if (!(ghost_visible >= 0.0 && ghost_visible <= min_visible)) {
    throw std::invalid_argument(
        "EvaluationOptions::ghost_visible is " + FormatNumber(ghost_visible) +
        "; it must be in [0, min_visible = " + FormatNumber(min_visible) + "].");
  }
}

std::vector<double> PrecisionCurveThresholdsPx() {
  std::vector<double> thresholds;
  for (int t = 0; t <= kPrecisionCurveMaxPx; ++t) thresholds.push_back(t);
  return thresholds;
}

std::vector<double> SuccessCurveThresholds() {
  std::vector<double> thresholds;
  // Computed from the integer step so that the last threshold is exactly 1.
  for (int i = 0; i <= kSuccessCurveSteps; ++i) {
    thresholds.push_back(static_cast<double>(i) / kSuccessCurveSteps);
  }
  return thresholds;
}

SequenceMetrics Evaluate(const std::vector<GroundTruthRow>& truth,
                         const std::vector<TrajectoryRow>& output,
                         const EvaluationOptions& options) {
  options.Validate();

  std::map<int, GroundTruthTrack> truth_tracks;
  std::map<int, OutputTrack> output_tracks;
  std::set<std::int64_t> annotated_frames;
  for (const GroundTruthRow& row : truth) {
    truth_tracks[row.id][row.frame] = &row;
    annotated_frames.insert(row.frame);
  }
  for (const TrajectoryRow& row : output) output_tracks[row.id][row.frame] = &row;

  // Per-frame views for the identity matching: scored GT rows and outputs with a circle.
  std::map<std::int64_t, std::vector<const GroundTruthRow*>> truth_by_frame;
  for (const auto& [id, track] : truth_tracks) {
    for (const auto& [frame, row] : track) {
      if (row->visible >= options.min_visible) truth_by_frame[frame].push_back(row);
    }
  }
  std::map<std::int64_t, std::vector<const TrajectoryRow*>> outputs_by_frame;
  for (const auto& [id, track] : output_tracks) {
    for (const auto& [frame, row] : track) {
      if (row->status != MarkerStatus::kLost && annotated_frames.count(frame) != 0) {
        outputs_by_frame[frame].push_back(row);
      }
    }
  }

  std::vector<int> truth_ids, output_ids;
  for (const auto& entry : truth_tracks) truth_ids.push_back(entry.first);
  for (const auto& entry : output_tracks) output_ids.push_back(entry.first);
  std::map<int, std::size_t> output_index;
  for (std::size_t j = 0; j < output_ids.size(); ++j) output_index[output_ids[j]] = j;

  // Global id mapping: maximise frames matched within the true radius.
  std::vector<std::vector<double>> co_occurrence(truth_ids.size(),
                                                 std::vector<double>(output_ids.size(), 0.0));
  for (const auto& [frame, truth_rows] : truth_by_frame) {
    const auto outputs = outputs_by_frame.find(frame);
    if (outputs == outputs_by_frame.end()) continue;
    for (const GroundTruthRow* gt : truth_rows) {
      const auto i = static_cast<std::size_t>(
          std::lower_bound(truth_ids.begin(), truth_ids.end(), gt->id) - truth_ids.begin());
      for (const TrajectoryRow* out : outputs->second) {
        if (CentreDistance(gt->circle, out->circle) <= gt->circle.r) {
          co_occurrence[i][output_index[out->id]] -= 1.0;  // negated: the solver minimises
        }
      }
    }
  }
  const std::vector<int> mapped_column = SolveAssignment(co_occurrence);
  std::map<int, int> output_of_truth;
  std::set<int> mapped_outputs;
  for (std::size_t i = 0; i < truth_ids.size(); ++i) {
    const int j = mapped_column[i];
    if (j >= 0 && co_occurrence[i][j] < 0.0) {
      output_of_truth[truth_ids[i]] = output_ids[j];
      mapped_outputs.insert(output_ids[j]);
    }
  }

  // Identity switches, CLEAR-MOT style.
  std::map<int, int> switches_of_truth;
  std::map<int, int> last_output_of_truth;
  for (const auto& [frame, truth_rows] : truth_by_frame) {
    const auto found = outputs_by_frame.find(frame);
    if (found == outputs_by_frame.end()) continue;
    const std::vector<const TrajectoryRow*>& outputs = found->second;
    std::vector<bool> truth_matched(truth_rows.size(), false);
    std::vector<bool> output_used(outputs.size(), false);
    // Pairs from the last match that are still within the gate persist (no switch).
    for (std::size_t i = 0; i < truth_rows.size(); ++i) {
      const auto last = last_output_of_truth.find(truth_rows[i]->id);
      if (last == last_output_of_truth.end()) continue;
      for (std::size_t j = 0; j < outputs.size(); ++j) {
        if (!output_used[j] && outputs[j]->id == last->second &&
            CentreDistance(truth_rows[i]->circle, outputs[j]->circle) <= truth_rows[i]->circle.r) {
          truth_matched[i] = true;
          output_used[j] = true;
        }
      }
    }
    std::vector<std::size_t> free_truth, free_outputs;
    for (std::size_t i = 0; i < truth_rows.size(); ++i) {
      if (!truth_matched[i]) free_truth.push_back(i);
    }
    for (std::size_t j = 0; j < outputs.size(); ++j) {
      if (!output_used[j]) free_outputs.push_back(j);
    }
    if (free_truth.empty() || free_outputs.empty()) continue;
    std::vector<std::vector<double>> distance(free_truth.size(),
                                              std::vector<double>(free_outputs.size()));
    for (std::size_t a = 0; a < free_truth.size(); ++a) {
      const GroundTruthRow* gt = truth_rows[free_truth[a]];
      for (std::size_t b = 0; b < free_outputs.size(); ++b) {
        const double d = CentreDistance(gt->circle, outputs[free_outputs[b]]->circle);
        distance[a][b] = d <= gt->circle.r ? d : kForbiddenCost;
      }
    }
    const std::vector<int> assigned = SolveAssignment(distance);
    for (std::size_t a = 0; a < free_truth.size(); ++a) {
      const int b = assigned[a];
      if (b < 0 || distance[a][b] >= kForbiddenCost) continue;
      const int truth_id = truth_rows[free_truth[a]]->id;
      const int output_id = outputs[free_outputs[b]]->id;
      const auto last = last_output_of_truth.find(truth_id);
      if (last != last_output_of_truth.end() && last->second != output_id) {
        ++switches_of_truth[truth_id];
      }
      last_output_of_truth[truth_id] = output_id;
    }
  }

  // Per-marker figures.
  SequenceMetrics sequence;
  sequence.frames_annotated = static_cast<int>(annotated_frames.size());
  sequence.precision_thresholds_px = options.precision_thresholds_px;
  std::vector<Sample> all_samples;
  const OutputTrack kNoOutput;
  for (const int truth_id : truth_ids) {
    const GroundTruthTrack& track = truth_tracks[truth_id];
    MarkerMetrics marker;
    marker.gt_id = truth_id;
    const auto mapped = output_of_truth.find(truth_id);
    if (mapped != output_of_truth.end()) marker.output_id = mapped->second;
    const OutputTrack& outputs =
        marker.output_id >= 0 ? output_tracks[marker.output_id] : kNoOutput;

    std::vector<Sample> samples;
    bool has_previous = false;
    bool previous_tracked = false;
    for (const std::int64_t frame : annotated_frames) {
      const auto gt_it = track.find(frame);
      const double visible = gt_it == track.end() ? 0.0 : gt_it->second->visible;
      if (visible < options.ghost_visible) {
        ++marker.frames_invisible;
        const auto out_it = outputs.find(frame);
        if (out_it != outputs.end() && out_it->second->status == MarkerStatus::kMeasured) {
          ++marker.ghosts;
        }
      }
      if (visible < options.min_visible) continue;
      const Circle& true_circle = gt_it->second->circle;
      Sample sample;
      if (const TrajectoryRow* out = OutputAt(outputs, frame)) {
        sample.has_output = true;
        sample.error_px = CentreDistance(out->circle, true_circle);
        sample.tracked = sample.error_px <= true_circle.r;
        sample.radius_error_px = std::abs(out->circle.r - true_circle.r);
        sample.iou = BoxIou(out->circle, true_circle);
      }
      if (has_previous && previous_tracked && !sample.tracked) ++marker.failure_events;
      has_previous = true;
      previous_tracked = sample.tracked;
      samples.push_back(sample);
    }
    FillFromSamples(samples, options, &marker);
    marker.identity_switches = switches_of_truth[truth_id];
    FinishGhostRate(&marker);

    all_samples.insert(all_samples.end(), samples.begin(), samples.end());
    sequence.failure_events += marker.failure_events;
    sequence.identity_switches += marker.identity_switches;
    sequence.ghosts += marker.ghosts;
    sequence.frames_invisible += marker.frames_invisible;
    sequence.markers.push_back(std::move(marker));
  }
  FillFromSamples(all_samples, options, &sequence);
  FinishGhostRate(&sequence);

  for (const auto& [id, track] : output_tracks) {
    if (mapped_outputs.count(id) != 0) continue;
    for (const auto& [frame, row] : track) {
      if (row->status == MarkerStatus::kMeasured && annotated_frames.count(frame) != 0) {
        ++sequence.spurious_outputs;
      }
    }
  }
  return sequence;
}

std::string SequenceMetrics::BriefReport() const {
  std::ostringstream out;
  out << (name.empty() ? "sequence" : name) << ": " << markers.size() << " markers, "
      << frames_annotated << " annotated frames, " << frames_scored << " scored marker-frames ("
      << frames_output << " with an output)\n";
  out << "  precision@1/2/5 px " << Fixed(precision_at_1px, 3) << " / "
      << Fixed(precision_at_2px, 3) << " / " << Fixed(precision_at_5px, 3) << ", success AUC "
      << Fixed(success_auc, 3) << "\n";
  out << "  centre error median " << Fixed(median_error_px, 3) << " px, p95 "
      << Fixed(p95_error_px, 3) << " px; radius error median " << Fixed(median_radius_error_px, 3)
      << " px\n";
  out << "  lost " << Fixed(100.0 * lost_share, 2) << " %, " << failure_events
      << " failure events, " << identity_switches << " identity switches, " << ghosts
      << " ghosts in " << frames_invisible << " invisible marker-frames, " << spurious_outputs
      << " spurious outputs\n";
  return out.str();
}

std::string ToJson(const std::vector<SequenceMetrics>& runs) {
  JsonWriter json;
  json.BeginArray();
  for (std::size_t r = 0; r < runs.size(); ++r) {
    const SequenceMetrics& run = runs[r];
    json.BeginObject();
    json.Field("name", std::string_view(RunName(run, r)));
    json.Field("frames_annotated", run.frames_annotated);
    json.Field("spurious_outputs", run.spurious_outputs);
    json.Field("precision_thresholds_px", run.precision_thresholds_px);
    WriteScores(run, &json);
    json.Key("markers");
    json.BeginArray();
    for (const MarkerMetrics& marker : run.markers) {
      json.BeginObject();
      json.Field("gt_id", marker.gt_id);
      json.Field("output_id", marker.output_id);
      WriteScores(marker, &json);
      json.EndObject();
    }
    json.EndArray();
    json.EndObject();
  }
  json.EndArray();
  return json.str() + "\n";
}

std::string FormatTable(const std::vector<SequenceMetrics>& runs) {
  const std::vector<Column>& columns = TableColumns();
  std::size_t name_width = 8;
  for (std::size_t r = 0; r < runs.size(); ++r) {
    name_width = std::max(name_width, RunName(runs[r], r).size());
  }
  std::vector<std::size_t> widths;
  for (const Column& column : columns) {
    std::size_t width = std::string(column.header).size();
    for (const SequenceMetrics& run : runs) width = std::max(width, column.format(run).size());
    widths.push_back(width);
  }
  std::ostringstream out;
  auto pad_right = [&](const std::string& text, std::size_t width) {
    out << text << std::string(width - std::min(width, text.size()), ' ');
  };
  auto pad_left = [&](const std::string& text, std::size_t width) {
    out << std::string(width - std::min(width, text.size()), ' ') << text;
  };
  pad_right("name", name_width);
  for (std::size_t c = 0; c < columns.size(); ++c) {
    out << "  ";
    pad_left(columns[c].header, widths[c]);
  }
  out << "\n";
  for (std::size_t r = 0; r < runs.size(); ++r) {
    pad_right(RunName(runs[r], r), name_width);
    for (std::size_t c = 0; c < columns.size(); ++c) {
      out << "  ";
      pad_left(columns[c].format(runs[r]), widths[c]);
    }
    out << "\n";
  }
  return out.str();
}

std::string FormatMarkdownTable(const std::vector<SequenceMetrics>& runs) {
  const std::vector<Column>& columns = TableColumns();
  std::ostringstream out;
  out << "| name |";
  for (const Column& column : columns) out << ' ' << column.header << " |";
  out << "\n|---|";
  for (std::size_t c = 0; c < columns.size(); ++c) out << "---:|";
  out << "\n";
  for (std::size_t r = 0; r < runs.size(); ++r) {
    std::string name = RunName(runs[r], r);
    // A '|' in a name would split the cell.
    std::replace(name.begin(), name.end(), '|', '/');
    out << "| " << name << " |";
    for (const Column& column : columns) out << ' ' << column.format(runs[r]) << " |";
    out << "\n";
  }
  return out.str();
}

}  // namespace sphere
