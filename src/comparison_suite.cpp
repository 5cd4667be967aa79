#include "sphere/comparison_suite.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <time.h>

#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/engine.hpp"
#include "sphere/hough_detector.hpp"
#include "sphere/synthetic_scene.hpp"
#include "sphere/tracking_plots.hpp"

namespace sphere {
namespace {

constexpr const char* kEngineName = "sphere engine";
constexpr const char* kHoughName = "Hough per frame";
constexpr const char* kPooled = "pooled";
// Frame and id offsets that keep scenarios apart when they are pooled into one evaluation.
constexpr int kPooledFrameStride = 1000000;
constexpr int kPooledIdStride = 100000;
// The Hough baseline accepts the nearest detection within this many last radii plus a margin;
// beyond it the detection belongs to something else (the fastest preset moves ~25 px/frame).
constexpr double kHoughGateRadii = 2.5;
constexpr double kHoughGateMarginPx = 20.0;
// Radius range of the Hough baseline, as shares of the smallest and largest followed radius.
constexpr double kHoughRadiusLow = 0.7;
constexpr double kHoughRadiusHigh = 1.5;
// Largest change of a marker's radius the Hough baseline accepts between frames, as a ratio:
// at 240 fps a ball approaching the camera grows by a few percent a frame.
constexpr double kHoughSizeChangeMax = 1.25;
// Share of the marker radius over which its brightness (V) is averaged: the rim is blurred
// into the background.
constexpr double kValueDiscShare = 0.7;
// Lost trackers have median errors of hundreds of px; the error plot is capped so that the
// differences that matter (tenths of a px to a few px) stay readable.
constexpr double kErrorPlotCapPx = 10.0;
// State of cv::theRNG() before the first repeat of an OpenCV tracker (then + repeat index).
constexpr std::uint64_t kPeerRngSeed = 0x5eed2019;

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Tracking speed is measured in this thread's CPU time: the machine is shared, and wall time
// would charge a tracker for other processes' load. With one OpenCV thread all of a tracker's
// work runs in the calling thread, so CPU time is its whole cost.
double ThreadCpuSeconds() {
  timespec now{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &now);
  return static_cast<double>(now.tv_sec) + 1e-9 * static_cast<double>(now.tv_nsec);
}

std::string PeerName(PeerKind kind) { return std::string("OpenCV ") + ToString(kind); }

std::string Fixed(double value, int digits) {
  if (!std::isfinite(value)) return "n/a";
  std::ostringstream out;
  out << std::fixed << std::setprecision(digits) << value;
  return out.str();
}

// A clip decoded into memory with its ground truth.
struct Clip {
  std::vector<cv::Mat> frames;  // BGR, after the codec round trip
  std::vector<double> times_s;
  std::vector<GroundTruthRow> truth;
  std::vector<GroundTruthRow> initial;  // frame-0 rows at least half visible
  double fps = 240.0;
};

Clip RenderClip(const synth::SceneOptions& scene, bool through_h264) {
  Clip clip;
  synth::SceneRenderer renderer(scene);
  clip.fps = renderer.Fps();
  std::vector<cv::Mat> raw(renderer.FrameCount());
  std::vector<GroundTruthRow> rows;
  for (int i = 0; i < renderer.FrameCount(); ++i) {
    renderer.Render(i, &raw[i], &rows);
    clip.truth.insert(clip.truth.end(), rows.begin(), rows.end());
    clip.times_s.push_back(renderer.FrameTime(i));
  }
  if (through_h264) {
    synth::RoundTripThroughCodec(raw, clip.fps, synth::Codec::kH264, &clip.frames);
  } else {
    clip.frames = std::move(raw);
  }
  for (const GroundTruthRow& row : clip.truth) {
    if (row.frame == 0 && row.visible >= 0.5) clip.initial.push_back(row);
  }
  return clip;
}

struct TimedRows {
  std::vector<TrajectoryRow> rows;
  double fps = 0.0;
};

TimedRows RunEngine(const Clip& clip) {
  std::vector<Circle> circles;
  std::vector<int> ids;
  for (const GroundTruthRow& row : clip.initial) {
    circles.push_back(row.circle);
    ids.push_back(row.id);
  }
  TimedRows out;
  out.rows.reserve(clip.frames.size() * circles.size());
  auto append = [&out](const FrameResult& result) { AppendTrajectoryRows(result, &out.rows); };
  auto engine = Engine::Create({});
  // Rows are appended outside the timed span so that only the engine's work is measured.
  double tracking_s = 0.0;
  double start_s = ThreadCpuSeconds();
  engine->Init(clip.frames[0], clip.times_s[0], circles, ids);
  tracking_s += ThreadCpuSeconds() - start_s;
  append(engine->InitialResult());
  for (std::size_t i = 1; i < clip.frames.size(); ++i) {
    start_s = ThreadCpuSeconds();
    const FrameResult& result =
        engine->Process(clip.frames[i], clip.times_s[i], static_cast<std::int64_t>(i));
    tracking_s += ThreadCpuSeconds() - start_s;
    append(result);
  }
  out.fps = static_cast<double>(clip.frames.size()) / std::max(tracking_s, 1e-9);
  return out;
}

TimedRows RunOpenCvPeer(PeerKind kind, const Clip& clip) {
  const FrameSource frames = [&clip](int index, cv::Mat* bgr) {
    if (index >= static_cast<int>(clip.frames.size())) return false;
    *bgr = clip.frames[static_cast<std::size_t>(index)];  // header copy, no pixel copy
    return true;
  };
  TimedRows out;
  const double start_s = ThreadCpuSeconds();
  out.rows = RunPeer(kind, frames, clip.fps, clip.initial);
  out.fps = static_cast<double>(clip.frames.size()) / std::max(ThreadCpuSeconds() - start_s, 1e-9);
  return out;
}

// The naive detector-only baseline the thesis's loop improves on: no prediction, no tracker,
// no refinement, the whole frame searched every frame at full resolution. Its only prior is the
// size of the markers it follows (as the thesis's offline-learned Hough radius range): the
// radius range spans the current radii, so it follows markers that grow or shrink.
TimedRows RunHoughBaseline(const Clip& clip) {
  struct Track {
    int id;
    Circle last;
  };
  std::vector<Track> tracks;
  for (const GroundTruthRow& row : clip.initial) tracks.push_back({row.id, row.circle});
  HoughDetector::Options hough;
  // The thesis's Hough as it was: our detector's re-fit of each circle to its rim is a
  // refinement, which this baseline does not have.
  hough.rim_refit = false;
  std::optional<HoughDetector> detector;
  auto configure = [&hough, &detector, &tracks] {
    double r_min = 1e9, r_max = 0.0;
    for (const Track& t : tracks) {
      r_min = std::min(r_min, t.last.r);
      r_max = std::max(r_max, t.last.r);
    }
    // Whole px so that the detector is rebuilt only when the range really moves.
    const double low = std::max(2.0, std::floor(kHoughRadiusLow * r_min));
    const double high = std::max(low + 1.0, std::ceil(kHoughRadiusHigh * r_max));
    if (detector && low == hough.min_radius_px && high == hough.max_radius_px) return;
    hough.min_radius_px = low;
    hough.max_radius_px = high;
    hough.min_dist_px = std::max(2.0, low);
    detector.emplace(hough);
  };
  TimedRows out;
  out.rows.reserve(clip.frames.size() * tracks.size());
  std::vector<CircleCandidate> candidates;
  std::vector<std::pair<Circle, MarkerStatus>> outcome(tracks.size());
  double tracking_s = 0.0;
  for (std::size_t i = 0; i < clip.frames.size(); ++i) {
    const cv::Mat& frame = clip.frames[i];
    const double start_s = ThreadCpuSeconds();
    if (i == 0) {
      for (std::size_t t = 0; t < tracks.size(); ++t) {
        outcome[t] = {tracks[t].last, MarkerStatus::kMeasured};
      }
    } else {
      configure();
      candidates.clear();
      detector->Detect(frame, cv::Rect(0, 0, frame.cols, frame.rows), &candidates);
      for (std::size_t t = 0; t < tracks.size(); ++t) {
        Track& track = tracks[t];
        const double gate_px = kHoughGateRadii * track.last.r + kHoughGateMarginPx;
        const CircleCandidate* best = nullptr;
        double best_d = gate_px;
        for (const CircleCandidate& c : candidates) {
          // A marker's own size bounds what it can become from one frame to the next; without
          // this a neighbouring larger circle (a wheel, a distractor) is taken, widens the
          // shared radius range and the baseline runs away to ever larger, slower searches.
          const double size_ratio = c.circle.r / track.last.r;
          if (size_ratio * kHoughSizeChangeMax < 1.0 || size_ratio > kHoughSizeChangeMax) continue;
          const double d = std::hypot(c.circle.cx - track.last.cx, c.circle.cy - track.last.cy);
          if (d <= best_d) {
            best_d = d;
            best = &c;
          }
        }
        if (best != nullptr) {
          track.last = best->circle;
          outcome[t] = {best->circle, MarkerStatus::kMeasured};
        } else {
          outcome[t] = {track.last, MarkerStatus::kLost};
        }
      }
    }
    tracking_s += ThreadCpuSeconds() - start_s;
    for (std::size_t t = 0; t < tracks.size(); ++t) {
      TrajectoryRow row;
      row.frame = static_cast<std::int64_t>(i);
      row.time_s = clip.times_s[i];
      row.id = tracks[t].id;
      row.status = outcome[t].second;
      if (row.status == MarkerStatus::kMeasured) {
        row.circle = outcome[t].first;
        row.quality = 1.0;
      }
      out.rows.push_back(row);
    }
  }
  out.fps = static_cast<double>(clip.frames.size()) / std::max(tracking_s, 1e-9);
  return out;
}

// Mean HSV value (max of B, G, R) inside the frame-0 discs of the initial markers.
double MarkerValueMean(const Clip& clip) {
  const cv::Mat& frame = clip.frames.front();
  double sum = 0.0;
  long count = 0;
  for (const GroundTruthRow& row : clip.initial) {
    const double reach = kValueDiscShare * row.circle.r;
    const int x0 = std::max(0, static_cast<int>(std::floor(row.circle.cx - reach)));
    const int x1 = std::min(frame.cols - 1, static_cast<int>(std::ceil(row.circle.cx + reach)));
    const int y0 = std::max(0, static_cast<int>(std::floor(row.circle.cy - reach)));
    const int y1 = std::min(frame.rows - 1, static_cast<int>(std::ceil(row.circle.cy + reach)));
    for (int y = y0; y <= y1; ++y) {
      const cv::Vec3b* line = frame.ptr<cv::Vec3b>(y);
      for (int x = x0; x <= x1; ++x) {
        if (std::hypot(x - row.circle.cx, y - row.circle.cy) > reach) continue;
        sum += std::max({line[x][0], line[x][1], line[x][2]});
        ++count;
      }
    }
  }
  return count > 0 ? sum / static_cast<double>(count) : 0.0;
}

// Runs every requested tracker on one clip; each result keeps its rows for pooling.
struct ScenarioRun {
  std::vector<TrackerResult> results;
  std::vector<std::vector<std::vector<TrajectoryRow>>> rows;  // [tracker][repeat]
};

ScenarioRun RunTrackers(const ComparisonOptions& options, const std::string& scenario,
                        const Clip& clip, const std::vector<PeerKind>& peers, int peer_repeats,
                        const ProgressSink& progress) {
  ScenarioRun run;
  auto add = [&](const std::string& name, int repeats,
                 const std::function<TimedRows(int repeat)>& once) {
    TrackerResult result;
    result.scenario = scenario;
    result.tracker = name;
    result.markers = static_cast<int>(clip.initial.size());
    result.frames = static_cast<int>(clip.frames.size());
    std::vector<std::vector<TrajectoryRow>> all_rows;
    for (int r = 0; r < repeats; ++r) {
      TimedRows timed = once(r);
      SequenceMetrics metrics = Evaluate(clip.truth, timed.rows);
      metrics.name = name;
      result.runs.push_back(std::move(metrics));
      result.fps.push_back(timed.fps);
      all_rows.push_back(std::move(timed.rows));
    }
    if (progress) {
      progress(scenario + ": " + name + " P@2 " + Fixed(result.precision_at_2px().mean, 3) + ", " +
               Fixed(result.fps_stats().mean, 0) + " fps");
    }
    run.results.push_back(std::move(result));
    run.rows.push_back(std::move(all_rows));
  };
  if (options.engine) {
    add(kEngineName, options.engine_repeats, [&](int) { return RunEngine(clip); });
  }
  for (PeerKind kind : peers) {
    const bool repeated =
        std::count(options.repeated_peers.begin(), options.repeated_peers.end(), kind) > 0;
    add(PeerName(kind), repeated ? peer_repeats : 1, [&](int repeat) {
      // theRNG() is per thread: a fixed state per repeat makes the run reproducible whichever
      // worker thread runs it and whatever ran on that thread before.
      cv::theRNG().state = kPeerRngSeed + static_cast<std::uint64_t>(repeat);
      return RunOpenCvPeer(kind, clip);
    });
  }
  if (options.hough_baseline) add(kHoughName, 1, [&](int) { return RunHoughBaseline(clip); });
  return run;
}

// Restores OpenCV's thread count however RunComparison leaves.
class SingleThreadScope {
 public:
  SingleThreadScope() : previous_(cv::getNumThreads()) { cv::setNumThreads(1); }
  ~SingleThreadScope() { cv::setNumThreads(previous_); }
  SingleThreadScope(const SingleThreadScope&) = delete;
  SingleThreadScope& operator=(const SingleThreadScope&) = delete;

 private:
  int previous_;
};

std::string JsonString(const std::string& text) {
  std::string out = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buffer[8];
      std::snprintf(buffer, sizeof buffer, "\\u%04x", static_cast<unsigned char>(c));
      out += buffer;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

std::string JsonNumber(double value) {
  if (!std::isfinite(value)) return "null";
  std::ostringstream out;
  out << std::setprecision(10) << value;
  return out.str();
}

std::string JsonStats(const FigureStats& s) {
  return "{\"mean\": " + JsonNumber(s.mean) + ", \"min\": " + JsonNumber(s.min) +
         ", \"max\": " + JsonNumber(s.max) + ", \"count\": " + std::to_string(s.count) + "}";
}

std::string JsonResult(const TrackerResult& r) {
  std::ostringstream out;
  out << "{\"scenario\": " << JsonString(r.scenario) << ", \"tracker\": " << JsonString(r.tracker)
      << ", \"markers\": " << r.markers << ", \"frames\": " << r.frames
      << ", \"repeats\": " << r.runs.size()
      << ", \"precision_at_1px\": " << JsonStats(r.precision_at_1px())
      << ", \"precision_at_2px\": " << JsonStats(r.precision_at_2px())
      << ", \"median_error_px\": " << JsonStats(r.median_error_px())
      << ", \"failure_events\": " << JsonStats(r.failure_events())
      << ", \"success_auc\": " << JsonStats(r.success_auc())
      << ", \"fps\": " << JsonStats(r.fps_stats()) << ", \"fps_runs\": [";
  for (std::size_t i = 0; i < r.fps.size(); ++i) out << (i ? ", " : "") << JsonNumber(r.fps[i]);
  out << "], \"runs\": " << ToJson(r.runs) << "}";
  return out.str();
}

// "0.523" for one run or identical runs, "0.523 (0.49–0.62)" when repeats differ.
std::string Cell(const FigureStats& s, int digits) {
  if (s.count == 0) return "n/a";
  std::string text = Fixed(s.mean, digits);
  if (s.count > 1 && Fixed(s.min, digits) != Fixed(s.max, digits)) {
    text += " (" + Fixed(s.min, digits) + "–" + Fixed(s.max, digits) + ")";
  }
  return text;
}

std::string SafeFileName(const std::string& name) {
  std::string out;
  for (char c : name) out += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return out;
}

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary);
  file << text;
  if (!file) throw std::runtime_error("cannot write " + path);
}

std::vector<SequenceMetrics> Representatives(const std::vector<const TrackerResult*>& results) {
  std::vector<SequenceMetrics> runs;
  for (const TrackerResult* r : results) {
    if (!r->runs.empty()) runs.push_back(r->Representative());
  }
  return runs;
}

// Every figure on which a peer beats the engine on average, "scenario: peer figure".
std::vector<std::string> EngineLosses(const ComparisonReport& report) {
  std::vector<std::string> losses;
  std::vector<std::string> scenarios = report.scenarios;
  scenarios.push_back(kPooled);
  for (const std::string& scenario : scenarios) {
    const std::vector<const TrackerResult*> results = report.Scenario(scenario);
    const TrackerResult* ours = nullptr;
    for (const TrackerResult* r : results) {
      if (r->tracker == kEngineName) ours = r;
    }
    if (ours == nullptr) continue;
    for (const TrackerResult* peer : results) {
      if (peer == ours) continue;
      auto note = [&](const char* figure, double us, double them, int digits) {
        losses.push_back(scenario + ": " + peer->tracker + " " + figure + " " +
                         Fixed(them, digits) + " vs ours " + Fixed(us, digits));
      };
      const double p2_us = ours->precision_at_2px().mean, p2_them = peer->precision_at_2px().mean;
      if (p2_them > p2_us + 1e-9) note("P@2", p2_us, p2_them, 3);
      const double p1_us = ours->precision_at_1px().mean, p1_them = peer->precision_at_1px().mean;
      if (p1_them > p1_us + 1e-9) note("P@1", p1_us, p1_them, 3);
      const double f_us = ours->failure_events().mean, f_them = peer->failure_events().mean;
      if (f_them < f_us - 1e-9) note("failure events", f_us, f_them, 1);
      const double m_us = ours->median_error_px().mean, m_them = peer->median_error_px().mean;
      if (std::isfinite(m_them) && (!std::isfinite(m_us) || m_them < m_us - 1e-9)) {
        note("median error px", m_us, m_them, 2);
      }
      const double a_us = ours->success_auc().mean, a_them = peer->success_auc().mean;
      if (a_them > a_us + 1e-9) note("success AUC", a_us, a_them, 3);
      const double s_us = ours->fps_stats().mean, s_them = peer->fps_stats().mean;
      if (s_them > s_us) note("fps", s_us, s_them, 0);
    }
  }
  return losses;
}

}  // namespace

void ComparisonOptions::Validate() const {
  auto fail = [](const std::string& message) { throw std::invalid_argument(message); };
  const std::vector<std::string> known = synth::PresetNames();
  for (const std::string& preset : presets) {
    if (std::find(known.begin(), known.end(), preset) == known.end()) {
      fail("ComparisonOptions::presets holds \"" + preset + "\"; it must be a synthetic preset.");
    }
  }
  if (frames < 2 || frames > 100000) {
    fail("ComparisonOptions::frames is " + std::to_string(frames) + "; it must be in 2..100000.");
  }
  for (std::size_t i = 0; i < peers.size(); ++i) {
    if (std::count(peers.begin(), peers.end(), peers[i]) > 1) {
      fail(std::string("ComparisonOptions::peers lists \"") + ToString(peers[i]) +
           "\" twice; each peer may appear once.");
    }
  }
  for (PeerKind kind : brightness_peers) {
    if (std::count(brightness_peers.begin(), brightness_peers.end(), kind) > 1) {
      fail(std::string("ComparisonOptions::brightness_peers lists \"") + ToString(kind) +
           "\" twice; each peer may appear once.");
    }
  }
  if (engine_repeats < 1 || engine_repeats > 20) {
    fail("ComparisonOptions::engine_repeats is " + std::to_string(engine_repeats) +
         "; it must be in 1..20.");
  }
  if (peer_repeats < 1 || peer_repeats > 20) {
    fail("ComparisonOptions::peer_repeats is " + std::to_string(peer_repeats) +
         "; it must be in 1..20.");
  }
  if (brightness_study) {
    if (std::find(known.begin(), known.end(), brightness_preset) == known.end()) {
      fail("ComparisonOptions::brightness_preset is \"" + brightness_preset +
           "\"; it must be a synthetic preset.");
    }
    if (brightness_gains.empty()) {
      fail("ComparisonOptions::brightness_gains is empty; it needs at least one gain.");
    }
    for (double gain : brightness_gains) {
      if (!(gain >= 0.05 && gain <= 4.0)) {
        fail("ComparisonOptions::brightness_gains holds " + std::to_string(gain) +
             "; each gain must be in 0.05..4.");
      }
    }
    if (brightness_frames < 2 || brightness_frames > 100000) {
      fail("ComparisonOptions::brightness_frames is " + std::to_string(brightness_frames) +
           "; it must be in 2..100000.");
    }
  }
  if (plot_width_px < 240 || plot_width_px > 4000) {
    fail("ComparisonOptions::plot_width_px is " + std::to_string(plot_width_px) +
         "; it must be in 240..4000.");
  }
  if (plot_height_px < 180 || plot_height_px > 4000) {
    fail("ComparisonOptions::plot_height_px is " + std::to_string(plot_height_px) +
         "; it must be in 180..4000.");
  }
  if (brightness_peer_repeats < 1 || brightness_peer_repeats > 20) {
    fail("ComparisonOptions::brightness_peer_repeats is " +
         std::to_string(brightness_peer_repeats) + "; it must be in 1..20.");
  }
  if (jobs < 1 || jobs > 16) {
    fail("ComparisonOptions::jobs is " + std::to_string(jobs) + "; it must be in 1..16.");
  }
  if (!engine && peers.empty() && !hough_baseline) {
    fail("ComparisonOptions runs no tracker; enable engine, peers or hough_baseline.");
  }
}

FigureStats FigureStats::Of(const std::vector<double>& values) {
  FigureStats s;
  double sum = 0.0;
  for (double v : values) {
    if (!std::isfinite(v)) continue;
    sum += v;
    s.min = s.count == 0 ? v : std::min(s.min, v);
    s.max = s.count == 0 ? v : std::max(s.max, v);
    ++s.count;
  }
  if (s.count > 0) s.mean = sum / s.count;
  return s;
}

namespace {
template <typename Getter>
FigureStats StatsOver(const std::vector<SequenceMetrics>& runs, Getter get) {
  std::vector<double> values;
  for (const SequenceMetrics& m : runs) values.push_back(get(m));
  return FigureStats::Of(values);
}
}  // namespace

FigureStats TrackerResult::precision_at_1px() const {
  return StatsOver(runs, [](const SequenceMetrics& m) { return m.precision_at_1px; });
}
FigureStats TrackerResult::precision_at_2px() const {
  return StatsOver(runs, [](const SequenceMetrics& m) { return m.precision_at_2px; });
}
FigureStats TrackerResult::median_error_px() const {
  return StatsOver(runs, [](const SequenceMetrics& m) { return m.median_error_px; });
}
FigureStats TrackerResult::failure_events() const {
  return StatsOver(runs,
                   [](const SequenceMetrics& m) { return static_cast<double>(m.failure_events); });
}
FigureStats TrackerResult::success_auc() const {
  return StatsOver(runs, [](const SequenceMetrics& m) { return m.success_auc; });
}
FigureStats TrackerResult::fps_stats() const { return FigureStats::Of(fps); }

const SequenceMetrics& TrackerResult::Representative() const {
  std::vector<std::size_t> order(runs.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [this](std::size_t a, std::size_t b) {
    return runs[a].precision_at_2px < runs[b].precision_at_2px;
  });
  return runs[order[(order.size() - 1) / 2]];
}

std::vector<const TrackerResult*> ComparisonReport::Scenario(const std::string& scenario) const {
  std::vector<const TrackerResult*> out;
  for (const TrackerResult& r : results) {
    if (r.scenario == scenario) out.push_back(&r);
  }
  return out;
}

ComparisonReport RunComparison(const ComparisonOptions& options, const ProgressSink& progress) {
  options.Validate();
  const Clock::time_point start = Clock::now();
  const SingleThreadScope single_thread;
  ComparisonReport report;
  report.options = options;
  report.machine = DescribeMachine();
  std::mutex progress_mutex;
  const ProgressSink say = [&progress, &progress_mutex, start](const std::string& line) {
    if (!progress) return;
    const std::lock_guard<std::mutex> lock(progress_mutex);
    progress("[" + Fixed(SecondsSince(start), 0) + " s] " + line);
  };

  // One work item per clip: the scenarios, then the gains of the brightness study. Items are
  // independent; with jobs > 1 they run on worker threads, each tracker still on one thread.
  struct Item {
    std::string label;
    synth::SceneOptions scene;
    std::size_t frames = 0;
    std::vector<PeerKind> peers;
    int peer_repeats = 1;
    ScenarioRun run;
    std::vector<GroundTruthRow> truth;
    double marker_value_mean = 0.0;
    std::exception_ptr failure;
  };
  std::vector<Item> items;
  for (const std::string& preset : options.presets) {
    Item item;
    item.label = preset;
    item.scene = synth::PresetOptions(preset, options.frames, options.seed);
    item.frames = static_cast<std::size_t>(options.frames);
    item.peers = options.peers;
    item.peer_repeats = options.peer_repeats;
    items.push_back(std::move(item));
  }
  const std::size_t scenario_count = items.size();
  if (options.brightness_study) {
    for (double gain : options.brightness_gains) {
      synth::SceneOptions scene =
          synth::PresetOptions(options.brightness_preset, options.brightness_frames, options.seed);
      scene.gain = gain;
      scene.gain_end.reset();
      Item item;
      item.label = "gain " + Fixed(gain, 2);
      item.scene = std::move(scene);
      item.frames = static_cast<std::size_t>(options.brightness_frames);
      item.peers = options.brightness_peers;
      item.peer_repeats = options.brightness_peer_repeats;
      items.push_back(std::move(item));
    }
  }
  std::atomic<std::size_t> next{0};
  auto work = [&] {
    for (std::size_t k = next++; k < items.size(); k = next++) {
      Item& item = items[k];
      try {
        say(item.label + ": rendering " + std::to_string(item.frames) + " frames" +
            (options.through_h264 ? " through H.264" : ""));
        Clip clip = RenderClip(item.scene, options.through_h264);
        item.run = RunTrackers(options, item.label, clip, item.peers, item.peer_repeats, say);
        item.marker_value_mean = MarkerValueMean(clip);
        item.truth = std::move(clip.truth);
      } catch (...) {
        item.failure = std::current_exception();
      }
    }
  };
  {
    std::vector<std::thread> workers;
    const int extra = std::min<int>(options.jobs, static_cast<int>(items.size())) - 1;
    for (int w = 0; w < extra; ++w) workers.emplace_back(work);
    work();
    for (std::thread& w : workers) w.join();
  }
  for (const Item& item : items) {
    if (item.failure) std::rethrow_exception(item.failure);
  }

  // Pooled evaluation: every scenario's rows with frames and ids moved apart.
  std::vector<GroundTruthRow> pooled_truth;
  std::vector<std::vector<std::vector<TrajectoryRow>>> pooled_rows;  // [tracker][repeat]
  std::vector<TrackerResult> pooled;
  for (std::size_t s = 0; s < scenario_count; ++s) {
    ScenarioRun& run = items[s].run;
    report.scenarios.push_back(items[s].label);
    const int frame_offset = static_cast<int>(s) * kPooledFrameStride;
    const int id_offset = static_cast<int>(s) * kPooledIdStride;
    for (GroundTruthRow row : items[s].truth) {
      row.frame += frame_offset;
      row.id += id_offset;
      pooled_truth.push_back(row);
    }
    if (pooled.empty()) {
      pooled_rows.resize(run.results.size());
      for (const TrackerResult& r : run.results) {
        TrackerResult p;
        p.scenario = kPooled;
        p.tracker = r.tracker;
        p.fps.assign(r.fps.size(), 0.0);  // accumulates tracking seconds until the end
        pooled.push_back(std::move(p));
      }
    }
    for (std::size_t t = 0; t < run.results.size(); ++t) {
      TrackerResult& p = pooled[t];
      const TrackerResult& r = run.results[t];
      p.markers += r.markers;
      p.frames += r.frames;
      pooled_rows[t].resize(run.rows[t].size());
      for (std::size_t k = 0; k < run.rows[t].size(); ++k) {
        for (TrajectoryRow row : run.rows[t][k]) {
          row.frame += frame_offset;
          row.id += id_offset;
          pooled_rows[t][k].push_back(row);
        }
        p.fps[k] += r.frames / r.fps[k];
      }
    }
    for (TrackerResult& r : run.results) report.results.push_back(std::move(r));
  }
  for (std::size_t t = 0; t < pooled.size(); ++t) {
    TrackerResult& p = pooled[t];
    for (std::size_t k = 0; k < pooled_rows[t].size(); ++k) {
      SequenceMetrics metrics = Evaluate(pooled_truth, pooled_rows[t][k]);
      metrics.name = p.tracker;
      p.runs.push_back(std::move(metrics));
      p.fps[k] = p.frames / std::max(p.fps[k], 1e-9);
    }
    report.results.push_back(std::move(p));
  }

  for (std::size_t k = scenario_count; k < items.size(); ++k) {
    BrightnessPoint point;
    point.gain = items[k].scene.gain;
    point.marker_value_mean = items[k].marker_value_mean;
    point.trackers = std::move(items[k].run.results);
    report.brightness.push_back(std::move(point));
  }
  report.elapsed_s = SecondsSince(start);
  return report;
}

std::string DescribeMachine() {
  std::string model = "unknown CPU";
  int logical = 0;
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("model name", 0) == 0) {
      ++logical;
      const std::size_t colon = line.find(':');
      if (colon != std::string::npos) model = line.substr(colon + 2);
    }
  }
  std::ostringstream out;
  out << model << ", " << logical << " logical cores, OpenCV " << CV_VERSION;
#if defined(__clang__)
  out << ", clang " << __clang_major__ << "." << __clang_minor__;
#elif defined(__GNUC__)
  out << ", gcc " << __GNUC__ << "." << __GNUC_MINOR__;
#endif
  return out.str();
}

std::string FormatComparisonText(const ComparisonReport& report) {
  std::ostringstream out;
  out << std::left << std::setw(12) << "scenario" << std::setw(18) << "tracker" << std::right
      << std::setw(7) << "runs" << std::setw(8) << "P@1" << std::setw(8) << "P@2" << std::setw(10)
      << "med px" << std::setw(10) << "failures" << std::setw(8) << "AUC" << std::setw(9) << "fps"
      << std::setw(14) << "P@2 range"
      << "\n";
  auto row = [&out](const TrackerResult& r) {
    const FigureStats p2 = r.precision_at_2px();
    out << std::left << std::setw(12) << r.scenario << std::setw(18) << r.tracker << std::right
        << std::setw(7) << r.runs.size() << std::setw(8) << Fixed(r.precision_at_1px().mean, 3)
        << std::setw(8) << Fixed(p2.mean, 3) << std::setw(10) << Fixed(r.median_error_px().mean, 2)
        << std::setw(10) << Fixed(r.failure_events().mean, 1) << std::setw(8)
        << Fixed(r.success_auc().mean, 3) << std::setw(9) << Fixed(r.fps_stats().mean, 0)
        << std::setw(14) << (Fixed(p2.min, 3) + "-" + Fixed(p2.max, 3)) << "\n";
  };
  for (const TrackerResult& r : report.results) row(r);
  for (const BrightnessPoint& point : report.brightness) {
    for (const TrackerResult& r : point.trackers) row(r);
  }
  return out.str();
}

std::string FormatComparisonMarkdown(const ComparisonReport& report,
                                     const std::string& command_line) {
  const ComparisonOptions& o = report.options;
  std::ostringstream out;
  out << "# Comparison: sphere engine vs OpenCV trackers vs per-frame Hough\n\n";
  if (!command_line.empty()) out << "Command: `" << command_line << "`\n\n";
  out << "Machine: " << report.machine << ". Wall time " << Fixed(report.elapsed_s, 0)
      << " s, one OpenCV thread.\n\n";
  std::string repeated;
  for (PeerKind kind : o.repeated_peers)
    repeated += (repeated.empty() ? "" : ", ") + PeerName(kind);
  out << "Protocol: " << o.frames << " frames per scenario (seed " << o.seed << "), "
      << (o.through_h264 ? "H.264-compressed then decoded" : "lossless")
      << "; every tracker starts from the frame-0 ground truth (OTB one-pass). "
      << (repeated.empty() ? std::string("Every tracker runs once")
                           : repeated + " (output varies from run to run) run " +
                                 std::to_string(o.peer_repeats) + " times per scenario and " +
                                 std::to_string(o.brightness_peer_repeats) +
                                 " time(s) per gain, the other peers once")
      << ", our engine " << o.engine_repeats
      << " time(s); a cell shows the mean and, when runs differ, (min–max). "
         "fps = frames / tracking CPU time of the one thread (all markers of the clip; "
         "rendering and decoding excluded; CPU time because the machine is shared). "
         "P@k = share of scored (marker, frame) pairs with centre error <= k px; failures = "
         "tracked-to-lost switches; AUC = OTB success AUC (perfect = 0.952).\n\n";

  auto table = [&out](const std::vector<const TrackerResult*>& results) {
    out << "| tracker | P@1 | P@2 | median error px | failures | success AUC | fps |\n"
        << "|---|---|---|---|---|---|---|\n";
    for (const TrackerResult* r : results) {
      out << "| " << r->tracker << " | " << Cell(r->precision_at_1px(), 3) << " | "
          << Cell(r->precision_at_2px(), 3) << " | " << Cell(r->median_error_px(), 2) << " | "
          << Cell(r->failure_events(), 1) << " | " << Cell(r->success_auc(), 3) << " | "
          << Fixed(r->fps_stats().mean, 0) << " |\n";
    }
    out << "\n";
  };
  auto plots = [&out](const std::string& scenario) {
    const std::string name = SafeFileName(scenario);
    out << "[precision plot](precision_" << name << ".png) · [success plot](success_" << name
        << ".png)\n\n";
  };

  if (!report.scenarios.empty()) {
    const std::vector<const TrackerResult*> pooled = report.Scenario(kPooled);
    out << "## Pooled over all scenarios (" << (pooled.empty() ? 0 : pooled.front()->markers)
        << " marker tracks)\n\n";
    table(pooled);
    out << "![precision, pooled](precision_pooled.png) ![success, pooled](success_pooled.png)\n\n";
    for (const std::string& scenario : report.scenarios) {
      const std::vector<const TrackerResult*> results = report.Scenario(scenario);
      out << "## " << scenario << " (" << (results.empty() ? 0 : results.front()->markers)
          << " markers)\n\n";
      table(results);
      plots(scenario);
    }
  }

  if (!report.brightness.empty()) {
    out << "## Brightness study (" << o.brightness_preset << ", " << o.brightness_frames
        << " frames per gain)\n\n"
        << "The clip rendered with a global gain (clipping at 255). V = mean HSV value of the "
           "marker pixels on frame 0 (0..255, the thesis's axis). Each cell: precision@2px / "
           "median centre error in px. Each OpenCV tracker runs "
        << o.brightness_peer_repeats
        << " time(s) per gain; MIL is not in the sweep by default (5 frames/s with 6 markers, "
           "and it loses the markers at every brightness).\n\n";
    out << "| gain | marker V |";
    for (const TrackerResult& r : report.brightness.front().trackers)
      out << " " << r.tracker << " |";
    out << "\n|---|---|";
    for (std::size_t i = 0; i < report.brightness.front().trackers.size(); ++i) out << "---|";
    out << "\n";
    for (const BrightnessPoint& point : report.brightness) {
      out << "| " << Fixed(point.gain, 2) << " | " << Fixed(point.marker_value_mean, 0) << " |";
      for (const TrackerResult& r : point.trackers) {
        out << " " << Fixed(r.precision_at_2px().mean, 3) << " / "
            << Fixed(r.median_error_px().mean, 2) << " |";
      }
      out << "\n";
    }
    out << "\n![precision@2px vs brightness](brightness_precision.png) "
           "![median error vs brightness](brightness_error.png)\n\n";
  }

  out << "## Where the engine loses\n\n";
  const std::vector<std::string> losses = EngineLosses(report);
  if (losses.empty()) out << "Nowhere: the engine is at least as good on every figure.\n";
  for (const std::string& loss : losses) out << "- " << loss << "\n";
  out << "\n";
  return out.str();
}

std::string ComparisonToJson(const ComparisonReport& report) {
  std::ostringstream out;
  const ComparisonOptions& o = report.options;
  out << "{\n\"machine\": " << JsonString(report.machine)
      << ",\n\"elapsed_s\": " << JsonNumber(report.elapsed_s) << ",\n\"frames\": " << o.frames
      << ",\n\"seed\": " << o.seed << ",\n\"through_h264\": " << (o.through_h264 ? "true" : "false")
      << ",\n\"repeated_peers\": [";
  for (std::size_t i = 0; i < o.repeated_peers.size(); ++i) {
    out << (i ? ", " : "") << JsonString(ToString(o.repeated_peers[i]));
  }
  out << "],\n\"brightness_peer_repeats\": " << o.brightness_peer_repeats
      << ",\n\"peer_repeats\": " << o.peer_repeats << ",\n\"engine_repeats\": " << o.engine_repeats
      << ",\n\"results\": [";
  for (std::size_t i = 0; i < report.results.size(); ++i) {
    out << (i ? ",\n" : "\n") << JsonResult(report.results[i]);
  }
  out << "],\n\"brightness\": [";
  for (std::size_t i = 0; i < report.brightness.size(); ++i) {
    const BrightnessPoint& p = report.brightness[i];
    out << (i ? ",\n" : "\n") << "{\"gain\": " << JsonNumber(p.gain)
        << ", \"marker_value_mean\": " << JsonNumber(p.marker_value_mean) << ", \"trackers\": [";
    for (std::size_t t = 0; t < p.trackers.size(); ++t) {
      out << (t ? ",\n" : "\n") << JsonResult(p.trackers[t]);
    }
    out << "]}";
  }
  out << "]\n}\n";
  return out.str();
}

std::vector<std::string> WriteComparisonOutputs(const ComparisonReport& report,
                                                const std::string& directory,
                                                const std::string& command_line) {
  std::error_code error;
  std::filesystem::create_directories(directory, error);
  if (error) throw std::runtime_error("cannot create " + directory + ": " + error.message());
  const cv::Size size(report.options.plot_width_px, report.options.plot_height_px);
  std::vector<std::string> written;
  auto path = [&directory](const std::string& name) {
    return (std::filesystem::path(directory) / name).string();
  };
  auto write_png = [&](const std::string& name, const cv::Mat& image) {
    WritePng(path(name), image);
    written.push_back(path(name));
  };
  auto write_text = [&](const std::string& name, const std::string& text) {
    WriteText(path(name), text);
    written.push_back(path(name));
  };
  write_text("results.md", FormatComparisonMarkdown(report, command_line));
  write_text("results.json", ComparisonToJson(report));
  if (!report.scenarios.empty()) {
    std::vector<std::string> scenarios = report.scenarios;
    scenarios.push_back(kPooled);
    for (const std::string& scenario : scenarios) {
      const std::vector<SequenceMetrics> runs = Representatives(report.Scenario(scenario));
      const std::string name = SafeFileName(scenario);
      write_png("precision_" + name + ".png", DrawPrecisionPlot(runs, size));
      write_png("success_" + name + ".png", DrawSuccessPlot(runs, size));
    }
  }
  if (!report.brightness.empty()) {
    std::vector<PlotSeries> precision, error_px;
    for (std::size_t t = 0; t < report.brightness.front().trackers.size(); ++t) {
      PlotSeries p{report.brightness.front().trackers[t].tracker, {}, {}};
      PlotSeries e = p;
      for (const BrightnessPoint& point : report.brightness) {
        if (t >= point.trackers.size()) continue;
        p.x.push_back(point.marker_value_mean);
        p.y.push_back(point.trackers[t].precision_at_2px().mean);
        e.x.push_back(point.marker_value_mean);
        e.y.push_back(std::min(point.trackers[t].median_error_px().mean, kErrorPlotCapPx));
      }
      precision.push_back(std::move(p));
      error_px.push_back(std::move(e));
    }
    write_png("brightness_precision.png",
              DrawLinePlot("Precision@2px vs marker brightness", "mean marker V (0..255)",
                           "precision@2px", precision, size));
    write_png("brightness_error.png",
              DrawLinePlot("Median centre error vs marker brightness (capped at " +
                               Fixed(kErrorPlotCapPx, 0) + " px)",
                           "mean marker V (0..255)", "median centre error (px)", error_px, size));
  }
  return written;
}

}  // namespace sphere
