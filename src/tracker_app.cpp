#include "sphere/tracker_app.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "sphere/engine.hpp"
#include "sphere/engine_config.hpp"
#include "sphere/frame_format.hpp"
#include "sphere/streaming_tracker.hpp"
#include "sphere/trajectory_io.hpp"
#include "sphere/video_source.hpp"

namespace sphere {
namespace {

std::atomic<bool> g_signal_stop{false};

extern "C" void OnStopSignal(int) { g_signal_stop.store(true); }

// Installs SIGINT/SIGTERM handlers for the duration of a run, restoring the old ones after.
class SignalScope {
 public:
  SignalScope() {
    g_signal_stop.store(false);
    struct sigaction action {};
    action.sa_handler = OnStopSignal;
    sigemptyset(&action.sa_mask);
    sigaction(SIGINT, &action, &old_int_);
    sigaction(SIGTERM, &action, &old_term_);
  }
  ~SignalScope() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
  }

 private:
  struct sigaction old_int_ {};
  struct sigaction old_term_ {};
};

std::string DefaultCsvPath(const std::string& input) {
  namespace fs = std::filesystem;
  fs::path p(input);
  if (p.has_extension() && input.find('%') == std::string::npos && fs::exists(p)) {
    return (p.parent_path() / (p.stem().string() + "_trajectory.csv")).string();
  }
  return "sphere_trajectory.csv";  // camera or pattern: the working directory
}

// Per-marker counts for the summary.
struct MarkerTally {
  std::int64_t measured = 0, predicted = 0, lost = 0;
};

std::string JsonEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out;
}

// Writes `text` to `path` atomically: a temporary file beside it, then a rename.
void WriteFileAtomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::trunc);
    if (!f)
      throw std::runtime_error("cannot write " + tmp + ": check the folder exists and is writable");
    f << text;
    if (!f.flush()) throw std::runtime_error("cannot write " + tmp + ": disk full?");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + ec.message());
}

// Draws circles, ids and short trails, a colour per status.
class OverlayWriter {
 public:
  OverlayWriter(const std::string& path, double fps, cv::Size size) : path_(path) {
    const int fourcc = path.size() >= 4 && path.substr(path.size() - 4) == ".avi"
                           ? cv::VideoWriter::fourcc('M', 'J', 'P', 'G')
                           : cv::VideoWriter::fourcc('a', 'v', 'c', '1');
    writer_.open(path, cv::CAP_FFMPEG, fourcc, fps > 0 ? fps : 30.0, size);
    if (!writer_.isOpened()) {
      throw std::runtime_error("cannot write the overlay video " + path +
                               ": check the folder exists and the extension is .mp4 or .avi");
    }
  }
  void Write(const cv::Mat& frame, const FrameResult& result) {
    ToBgr8(frame, &canvas_);
    for (const MarkerState& m : result.markers) {
      auto& trail = trails_[m.id];
      if (m.status != MarkerStatus::kLost) {
        trail.push_back(cv::Point2d(m.circle.cx, m.circle.cy));
        if (trail.size() > kTrailLength) trail.pop_front();
      }
      const cv::Scalar colour = m.status == MarkerStatus::kMeasured    ? cv::Scalar(60, 220, 60)
                                : m.status == MarkerStatus::kPredicted ? cv::Scalar(0, 200, 255)
                                                                       : cv::Scalar(60, 60, 230);
      for (std::size_t i = 1; i < trail.size(); ++i) {
        cv::line(canvas_, ToPoint(trail[i - 1]), ToPoint(trail[i]), colour, 1, cv::LINE_AA, kShift);
      }
      if (m.status == MarkerStatus::kLost) continue;
      cv::circle(canvas_, ToPoint({m.circle.cx, m.circle.cy}),
                 static_cast<int>(std::lround(m.circle.r * (1 << kShift))), colour, 1, cv::LINE_AA,
                 kShift);
      cv::putText(canvas_, std::to_string(m.id),
                  cv::Point(static_cast<int>(m.circle.cx + m.circle.r + 2),
                            static_cast<int>(m.circle.cy - m.circle.r)),
                  cv::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv::LINE_AA);
    }
    writer_.write(canvas_);
  }

 private:
  static constexpr int kShift = 4;  // sub-pixel drawing: 1/16 px
  static constexpr std::size_t kTrailLength = 24;
  static cv::Point ToPoint(const cv::Point2d& p) {
    return {static_cast<int>(std::lround(p.x * (1 << kShift))),
            static_cast<int>(std::lround(p.y * (1 << kShift)))};
  }
  std::string path_;
  cv::VideoWriter writer_;
  cv::Mat canvas_;
  std::map<int, std::deque<cv::Point2d>> trails_;
};

void PrintProgress(std::int64_t done, std::int64_t total, double elapsed_s) {
  const double fps = elapsed_s > 0 ? done / elapsed_s : 0.0;
  std::ostringstream line;
  line << "\r";
  if (total > 0) {
    const double share = std::min(1.0, static_cast<double>(done) / total);
    const int width = 30;
    const int filled = static_cast<int>(share * width);
    line << "[" << std::string(filled, '#') << std::string(width - filled, '.') << "] "
         << std::setw(3) << static_cast<int>(share * 100) << "% ";
    const double eta = fps > 0 ? (total - done) / fps : 0.0;
    line << done << "/" << total << "  " << std::fixed << std::setprecision(0) << fps
         << " fps  ETA " << std::setprecision(1) << eta << " s   ";
  } else {
    line << done << " frames  " << std::fixed << std::setprecision(0) << fps << " fps   ";
  }
  std::cerr << line.str() << std::flush;
}

}  // namespace

std::vector<Circle> ParseInitCircles(const std::string& text) {
  std::vector<Circle> circles;
  std::stringstream items(text);
  std::string item;
  int index = 0;
  while (std::getline(items, item, ';')) {
    if (item.find_first_not_of(" \t") == std::string::npos) continue;
    std::stringstream fields(item);
    std::string field;
    double values[3];
    int n = 0;
    while (std::getline(fields, field, ',')) {
      if (n >= 3) break;
      try {
        std::size_t used = 0;
        values[n] = std::stod(field, &used);
        if (field.find_first_not_of(" \t", used) != std::string::npos)
          throw std::invalid_argument("");
      } catch (const std::exception&) {
        throw std::invalid_argument("--init: circle " + std::to_string(index) + " (\"" + item +
                                    "\"): \"" + field + "\" is not a number; expected x,y,r");
      }
      ++n;
    }
    if (n != 3 || std::getline(fields, field, ',')) {
      throw std::invalid_argument("--init: circle " + std::to_string(index) + " (\"" + item +
                                  "\") must have exactly three numbers x,y,r");
    }
    if (!(values[2] > 0)) {
      throw std::invalid_argument("--init: circle " + std::to_string(index) + " has radius " +
                                  field + "; it must be > 0");
    }
    circles.push_back(Circle{values[0], values[1], values[2]});
    ++index;
  }
  if (circles.empty())
    throw std::invalid_argument("--init: no circle given; expected \"x,y,r;x,y,r\"");
  return circles;
}

int RunTrackerApp(const TrackerAppOptions& options, std::atomic<bool>* stop_request) {
  const auto start = std::chrono::steady_clock::now();
  auto elapsed_s = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  SignalScope signals;
  auto stop_wanted = [&] {
    return g_signal_stop.load() || (stop_request != nullptr && stop_request->load());
  };

  // ---- Everything that can be wrong with the input is checked before the first frame. ----
  Engine::Options engine_options;
  std::unique_ptr<VideoSource> source;
  std::vector<Circle> init_circles;
  std::vector<int> init_ids;
  try {
    if (!options.config_path.empty()) engine_options = LoadEngineConfig(options.config_path);
    if (options.markers > 0 && options.markers > engine_options.max_markers) {
      engine_options.max_markers = options.markers;
    }
    engine_options.record_for_smoothing = options.smooth;
    engine_options.Validate();
    if (!options.init_circles.empty()) init_circles = ParseInitCircles(options.init_circles);
    if (!options.init_file.empty()) {
      const std::vector<GroundTruthRow> rows = ReadGroundTruthCsv(options.init_file);
      if (rows.empty()) {
        throw std::invalid_argument("--init-file " + options.init_file + " has no rows");
      }
      std::int64_t first = rows.front().frame;
      for (const GroundTruthRow& r : rows) first = std::min(first, r.frame);
      for (const GroundTruthRow& r : rows) {
        if (r.frame == first && r.visible > 0) {
          init_circles.push_back(r.circle);
          init_ids.push_back(r.id);
        }
      }
    }
    // Output folders are created as needed (`--out out/run1.csv` in a fresh checkout); one that
    // cannot be made shows up as the open errors below.
    for (const std::string& path : {options.out_csv, options.summary_json, options.overlay_video}) {
      const std::filesystem::path parent = std::filesystem::path(path).parent_path();
      std::error_code ignored;
      if (!path.empty() && !parent.empty()) std::filesystem::create_directories(parent, ignored);
    }
    // An unwritable summary would otherwise only show after the whole run.
    if (!options.summary_json.empty()) {
      const std::string probe = options.summary_json + ".tmp";
      if (!std::ofstream(probe, std::ios::trunc)) {
        throw std::runtime_error("cannot write the summary " + options.summary_json +
                                 ": check the folder exists and is writable");
      }
      std::error_code ignored;
      std::filesystem::remove(probe, ignored);
    }
    VideoSource::Options source_options;
    // 0 means "not given"; any other value is the caller's, so a negative or NaN rate from a
    // library caller is refused like a bad --fps instead of replaced by the default in silence.
    if (options.fps != 0.0) {
      source_options.fallback_fps = options.fps;
      try {
        source_options.Validate();
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(std::string("the frame rate (--fps, TrackerAppOptions::fps) "
                                                "is wrong: ") +
                                    e.what() + ", or 0 for the default");
      }
    }
    source = VideoSource::Open(options.input, source_options);
  } catch (const CsvError& e) {
    std::cerr << "sphere_tracker: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "sphere_tracker: " << e.what() << "\n";
    return kExitBadInput;
  }

  const std::string csv_path =
      options.out_csv.empty() ? DefaultCsvPath(options.input) : options.out_csv;
  std::unique_ptr<TrajectoryCsvWriter> csv;
  std::unique_ptr<OverlayWriter> overlay;
  std::unique_ptr<Engine> engine;
  std::vector<std::string> input_problems;

  // First frame: initialise or acquire.
  cv::Mat frame;
  std::int64_t frame_index = 0;
  double time_s = 0.0;
  std::string message;
  for (;;) {
    const VideoSource::ReadStatus status = source->Read(&frame, &frame_index, &time_s, &message);
    if (status == VideoSource::ReadStatus::kFrame) break;
    if (status == VideoSource::ReadStatus::kEnd) {
      std::cerr << "sphere_tracker: " << options.input << " has no decodable frame"
                << (message.empty() ? "" : ": " + message) << "\n";
      return kExitBadInput;
    }
    input_problems.push_back(message);
    if (!options.quiet) std::cerr << "sphere_tracker: warning: " << message << "\n";
  }
  const std::string frame_problem = DescribeFrameProblem(frame);
  if (!frame_problem.empty()) {
    std::cerr << "sphere_tracker: " << options.input << ": first " << frame_problem << "\n";
    return kExitBadInput;
  }

  std::map<int, MarkerTally> tallies;
  std::int64_t frames_done = 0;
  std::int64_t frames_with_error = 0;
  auto write_result = [&](const cv::Mat& image, const FrameResult& result) {
    for (const MarkerState& m : result.markers) {
      csv->Write(ToTrajectoryRow(result, m));
      MarkerTally& t = tallies[m.id];
      (m.status == MarkerStatus::kMeasured    ? t.measured
       : m.status == MarkerStatus::kPredicted ? t.predicted
                                              : t.lost)++;
    }
    csv->EndFrame();
    if (overlay) overlay->Write(image, result);
    if (!result.ok()) ++frames_with_error;
    ++frames_done;
  };
  // The engine is set up (Create, then Init or Acquire on the first frame) on a helper thread
  // while this one builds the streaming tracker, whose frame pool touches every page of its
  // buffers. Why: both are start-up costs paid before the first frame is tracked, mostly page
  // faults (~30 ms each on the athlete sample, on a VM where faults cost ~2 ms per MB), and
  // they share nothing: on two cores the run's fixed cost drops by the shorter of the two.
  auto set_up_engine = [&]() {
    engine = Engine::Create(engine_options);
    if (!init_circles.empty()) {
      engine->Init(frame, time_s, init_circles, init_ids, frame_index);
    } else {
      const int wanted = options.markers > 0 ? options.markers : engine_options.max_markers;
      const int found = engine->Acquire(frame, time_s, wanted, frame_index);
      if (found > 0 && found < wanted && !options.quiet) {
        std::cerr << "sphere_tracker: asked for " << wanted << " markers, found " << found
                  << " on frame " << frame_index << "; tracking those\n";
      }
      // Markers that come into view later (a clip that starts before the athlete is in
      // place) are acquired then; a clip where none is ever found is refused at the end.
      if (found == 0 && !options.quiet) {
        std::cerr << "sphere_tracker: no marker found on the first frame of " << options.input
                  << "; searching the following frames\n";
      }
    }
  };
  std::future<void> engine_ready = std::async(std::launch::async, set_up_engine);

  // ---- Decode on this thread, track on the streaming tracker's thread. ----
  std::string tracking_error;
  StreamingTracker::Options stream_options;
  stream_options.overflow = OverflowPolicy::kBlock;
  if (source->FrameCountHint() > 0) {
    // A recording makes the decoder wait for the tracker (kBlock) instead of losing frames, so
    // its queue only absorbs the jitter between decode and track times. Why not the default 32:
    // each pooled 848x480 BGR buffer is 1.2 MB allocated and touched before the first frame is
    // tracked, 34 of them ~30 ms of every run (5 % of the 480-frame sample), 10 ~8 ms. A
    // camera (no frame count) keeps the default, which absorbs 133 ms stalls at 240 fps.
    constexpr std::size_t kRecordingQueueFrames = 8;
    stream_options.queue_capacity = kRecordingQueueFrames;
  }
  // The first frame's size: the pool is built (and touched) now, alongside the engine's set-up.
  stream_options.expected_frame_size = frame.size();
  stream_options.expected_frame_type = frame.type();
  StreamingTracker stream(
      stream_options,
      [&](const cv::Mat& image, std::int64_t index, double t, FrameResult* result) {
        *result = engine->Process(image, t, index);
        write_result(image, *result);
      },
      // The processor already wrote the result; a callback (rather than poll mode) keeps the
      // tracking thread from waiting for a reader.
      [](const FrameResult&) {});
  try {
    engine_ready.get();
  } catch (const std::invalid_argument& e) {
    std::cerr << "sphere_tracker: " << e.what() << "\n";
    return kExitBadInput;
  }

  try {
    csv = std::make_unique<TrajectoryCsvWriter>(csv_path);
    if (!options.overlay_video.empty()) {
      overlay = std::make_unique<OverlayWriter>(options.overlay_video, source->Fps(), frame.size());
    }
  } catch (const std::exception& e) {
    std::cerr << "sphere_tracker: " << e.what() << "\n";
    return kExitBadInput;
  }

  write_result(frame, engine->InitialResult());

  const bool interactive = !options.quiet && isatty(STDERR_FILENO);
  const std::int64_t total = source->FrameCountHint();
  double last_progress_s = 0.0;
  bool interrupted = false;
  std::int64_t frames_read = 1;
  try {
    for (;;) {
      if (stop_wanted()) {
        interrupted = true;
        break;
      }
      if (options.max_frames > 0 && frames_read >= options.max_frames) break;
      const VideoSource::ReadStatus status = source->Read(&frame, &frame_index, &time_s, &message);
      if (status == VideoSource::ReadStatus::kEnd) break;
      if (status != VideoSource::ReadStatus::kFrame) {
        if (status == VideoSource::ReadStatus::kSizeChanged) {
          // The frame is tracked like the others, so it and every frame after it have rows; the
          // engine marks frames of another size than the first as errors with every marker lost.
          message +=
              " Tracking needs the first frame's size: frames of another size are written "
              "with every marker lost.";
        }
        input_problems.push_back(message);
        if (!options.quiet)
          std::cerr << (interactive ? "\n" : "") << "sphere_tracker: warning: " << message << "\n";
        if (status != VideoSource::ReadStatus::kSizeChanged) continue;
      }
      ++frames_read;
      // The decoder's next frame goes into the buffer handed back (no copy per frame).
      if (stream.PushBySwap(&frame, time_s, frame_index) != StreamingTracker::PushStatus::kQueued)
        break;
      if (interactive && elapsed_s() - last_progress_s > 0.1) {
        last_progress_s = elapsed_s();
        PrintProgress(frames_done, total, last_progress_s);
      }
    }
  } catch (const std::exception& e) {
    tracking_error = e.what();
  }
  stream.Stop();
  csv->Close();
  if (interactive) {
    PrintProgress(frames_done, total, elapsed_s());
    std::cerr << "\n";
  }

  if (options.smooth && !interrupted && tracking_error.empty()) {
    const std::vector<TrajectoryRow> smoothed = engine->SmoothedTrajectory();
    const std::string tmp = csv_path + ".smoothing";
    {
      TrajectoryCsvWriter writer(tmp);
      std::int64_t last_frame = smoothed.empty() ? 0 : smoothed.front().frame;
      for (const TrajectoryRow& row : smoothed) {
        if (row.frame != last_frame) writer.EndFrame();
        last_frame = row.frame;
        writer.Write(row);
      }
      writer.Close();
    }
    std::filesystem::rename(tmp, csv_path);
  }

  const double seconds = elapsed_s();
  const double fps = seconds > 0 ? frames_done / seconds : 0.0;
  const bool partial = interrupted || !tracking_error.empty();
  std::ostringstream json;
  json << std::fixed << std::setprecision(4);
  json << "{\n  \"input\": \"" << JsonEscape(options.input) << "\",\n"
       << "  \"trajectory_csv\": \"" << JsonEscape(csv_path) << "\",\n"
       << "  \"partial\": " << (partial ? "true" : "false") << ",\n"
       << "  \"interrupted\": " << (interrupted ? "true" : "false") << ",\n"
       << "  \"frames\": " << frames_done << ",\n"
       << "  \"frames_with_error\": " << frames_with_error << ",\n"
       << "  \"seconds\": " << seconds << ",\n  \"fps\": " << fps << ",\n"
       << "  \"smoothed\": " << (options.smooth && !partial ? "true" : "false") << ",\n"
       << "  \"input_problems\": [";
  for (std::size_t i = 0; i < input_problems.size(); ++i) {
    json << (i ? ", " : "") << "\"" << JsonEscape(input_problems[i]) << "\"";
  }
  json << "],\n  \"markers\": [";
  bool first_marker = true;
  for (const auto& [id, t] : tallies) {
    const double n = std::max<std::int64_t>(1, t.measured + t.predicted + t.lost);
    json << (first_marker ? "\n" : ",\n") << "    {\"id\": " << id
         << ", \"measured\": " << t.measured / n << ", \"predicted\": " << t.predicted / n
         << ", \"lost\": " << t.lost / n << "}";
    first_marker = false;
  }
  json << "\n  ]\n}\n";

  if (!options.quiet) {
    std::cerr << "sphere_tracker: " << frames_done << " frames in " << std::setprecision(2)
              << std::fixed << seconds << " s (" << std::setprecision(0) << fps << " fps)"
              << (partial ? ", PARTIAL run" : "") << "; trajectory in " << csv_path << "\n";
    for (const auto& [id, t] : tallies) {
      const double n = std::max<std::int64_t>(1, t.measured + t.predicted + t.lost);
      std::cerr << "  marker " << id << ": measured " << std::setprecision(1)
                << 100.0 * t.measured / n << " %, predicted " << 100.0 * t.predicted / n
                << " %, lost " << 100.0 * t.lost / n << " %\n";
    }
  }
  if (!options.summary_json.empty()) {
    try {
      WriteFileAtomically(options.summary_json, json.str());
    } catch (const std::exception& e) {
      std::cerr << "sphere_tracker: " << e.what() << "\n";
      return kExitBadInput;
    }
  }
  if (!tracking_error.empty()) {
    std::cerr << "sphere_tracker: internal error: " << tracking_error << "\n";
    return kExitInternalError;
  }
  if (engine->MarkerCount() == 0 && !interrupted) {
    std::cerr << "sphere_tracker: no marker found in any of the " << frames_done << " frames of "
              << options.input
              << "; give --init or --init-file, or a --config with the markers' signature\n";
    return kExitBadInput;
  }
  return kExitOk;
}

}  // namespace sphere
