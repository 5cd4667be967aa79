#include "sphere/calibration.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <map>
#include <optional>
#include <random>
#include <sstream>

#include "sphere/trajectory_io.hpp"

namespace sphere {
namespace {

template <typename T>
std::string Describe(const char* field, T value, const char* rule) {
  std::ostringstream s;
  s << "CalibrationOptions::" << field << " = " << value << " is invalid: it must be " << rule
    << ".";
  return s.str();
}

// Labels that stand for a visible marker (annotation files list visible markers only; GT files
// carry a visible share).
constexpr double kMinLabelVisible = 0.5;

std::vector<Circle> LabelCircles(const LabelledFrame& f) {
  std::vector<Circle> out;
  for (const GroundTruthRow& row : f.markers) {
    if (row.visible >= kMinLabelVisible && row.circle.r > 0) out.push_back(row.circle);
  }
  return out;
}

void Gather(const std::vector<LabelledFrame>& labelled, const std::vector<int>& which,
            std::vector<cv::Mat>* frames, std::vector<std::vector<Circle>>* circles,
            std::vector<std::int64_t>* indices) {
  for (int i : which) {
    frames->push_back(labelled[static_cast<std::size_t>(i)].image);
    circles->push_back(LabelCircles(labelled[static_cast<std::size_t>(i)]));
    indices->push_back(labelled[static_cast<std::size_t>(i)].frame_index);
  }
}

// The trajectory the calibrated detector measures over the clip, from the first labelled frame:
// per marker a Kalman prediction (starting noise), a search window around it, the best
// candidate inside the gate. Raw detected circles are recorded, not filtered states: the
// innovation likelihood needs the measurements themselves.
std::vector<MeasuredTrack> MeasureTracks(const Engine::Options& options, const LabelledFrame& first,
                                         const FrameSource& clip, const CalibrationOptions& calib) {
  struct Active {
    KalmanFilter filter;
    MeasuredTrack track;
    double last_r;
    bool alive = true;
  };
  std::vector<Active> active;
  MarkerDetector detector(options.detection);
  std::vector<CircleCandidate> found;
  cv::Mat frame;
  std::int64_t index = 0;
  double time_s = 0;
  int frames_after = 0;
  std::vector<MeasuredTrack> tracks;
  bool started = false;
  while (clip(&frame, &index, &time_s)) {
    if (!started) {
      if (index < first.frame_index) continue;
      if (index > first.frame_index) break;  // the labelled frame was never delivered
      for (const Circle& c : LabelCircles(first)) {
        Active a{KalmanFilter(options.filter), {}, c.r};
        CircleMeasurement m;
        m.circle = c;
        m.position_sigma_px = m.radius_sigma_px = calib.noise.start_position_sigma_px;
        a.filter.Init(m, time_s);
        a.track.times_s.push_back(time_s);
        a.track.circles.push_back(c);
        active.push_back(std::move(a));
      }
      started = true;
      continue;
    }
    if (++frames_after > calib.max_noise_frames) break;
    bool any_alive = false;
    for (Active& a : active) {
      if (!a.alive) continue;
      if (!(time_s > a.filter.time_s())) continue;
      a.filter.Predict(time_s);
      const Circle prior = a.filter.circle();
      const double sigma = a.filter.PositionSigmaPx();
      const double half = std::min(options.max_search_half_px,
                                   std::max(options.search_sigmas * sigma,
                                            options.search_radius_scale * std::max(prior.r, 1.0)));
      const cv::Rect window = cv::Rect(static_cast<int>(std::floor(prior.cx - half)),
                                       static_cast<int>(std::floor(prior.cy - half)),
                                       static_cast<int>(std::ceil(2 * half)) + 1,
                                       static_cast<int>(std::ceil(2 * half)) + 1) &
                              cv::Rect(0, 0, frame.cols, frame.rows);
      bool measured = false;
      if (window.area() > 0) {
        detector.Detect(frame, window, prior, sigma, &found);
        for (const CircleCandidate& c : found) {
          if (c.score < options.min_detection_score) break;
          CircleMeasurement m;
          m.circle = c.circle;
          m.position_sigma_px = m.radius_sigma_px = calib.noise.start_position_sigma_px;
          if (std::abs(c.circle.r - a.last_r) > options.max_radius_change * a.last_r) continue;
          if (!a.filter.Gate(m)) continue;
          a.filter.Update(m);
          a.last_r = c.circle.r;
          a.track.times_s.push_back(time_s);
          a.track.circles.push_back(c.circle);
          measured = true;
          break;
        }
      }
      if (!measured && a.filter.TimeSinceUpdateS() > calib.max_gap_s) a.alive = false;
      any_alive = any_alive || a.alive;
    }
    if (!any_alive) break;
  }
  for (Active& a : active) {
    if (a.track.circles.size() >= 2) tracks.push_back(std::move(a.track));
  }
  return tracks;
}

std::string Percent(double share) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(1) << 100.0 * share << " %";
  return s.str();
}

std::string JsonScore(const DetectionScore& s) {
  std::ostringstream o;
  o << "{\"error\": " << s.error << ", \"recall\": " << s.recall
    << ", \"mean_error_radii\": " << s.mean_error_radii << ", \"markers\": " << s.markers
    << ", \"detected\": " << s.detected << ", \"false_detections\": " << s.false_detections << "}";
  return o.str();
}

std::string JsonEscape(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out;
}

}  // namespace

void CalibrationOptions::Validate() const {
  if (!(fit_share > 0 && fit_share < 1))
    throw std::invalid_argument(Describe("fit_share", fit_share, "in (0, 1)"));
  if (max_noise_frames < 10)
    throw std::invalid_argument(Describe("max_noise_frames", max_noise_frames, ">= 10"));
  if (!(max_gap_s > 0)) throw std::invalid_argument(Describe("max_gap_s", max_gap_s, "> 0 s"));
  signature.Validate();
  detection.Validate();
  noise.Validate();
}

FrameSource ClipFrames(VideoSource* source) {
  return [source](cv::Mat* frame, std::int64_t* frame_index, double* time_s) {
    std::string message;
    for (;;) {
      const VideoSource::ReadStatus status = source->Read(frame, frame_index, time_s, &message);
      if (status == VideoSource::ReadStatus::kFrame ||
          status == VideoSource::ReadStatus::kSizeChanged)
        return true;
      if (status == VideoSource::ReadStatus::kEnd) return false;
    }
  };
}

void SplitFitCheck(int count, double fit_share, std::uint64_t seed, std::vector<int>* fit,
                   std::vector<int>* check) {
  if (count < kMinLabelledFrames) {
    throw CalibrationInputError(
        "calibration needs at least " + std::to_string(kMinLabelledFrames) +
        " annotated frames (some to fit, at least one to check the result), but " +
        std::to_string(count) + (count == 1 ? " was" : " were") + " given.");
  }
  std::vector<int> order(static_cast<std::size_t>(count));
  for (int i = 0; i < count; ++i) order[static_cast<std::size_t>(i)] = i;
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  const int n_fit = std::clamp(static_cast<int>(std::lround(fit_share * count)), 1, count - 1);
  fit->assign(order.begin(), order.begin() + n_fit);
  check->assign(order.begin() + n_fit, order.end());
  std::sort(fit->begin(), fit->end());
  std::sort(check->begin(), check->end());
}

void CheckLabelsInsideFrame(const std::vector<LabelledFrame>& labelled) {
  for (const LabelledFrame& f : labelled) {
    const double diagonal = std::hypot(f.image.cols, f.image.rows);
    for (const GroundTruthRow& row : f.markers) {
      const Circle& c = row.circle;
      if (!(c.cx >= 0 && c.cy >= 0 && c.cx <= f.image.cols - 1 && c.cy <= f.image.rows - 1 &&
            c.r > 0 && c.r < diagonal)) {
        std::ostringstream s;
        s << "annotation of marker " << row.id << " on frame " << f.frame_index << " (cx " << c.cx
          << ", cy " << c.cy << ", r " << c.r << ") lies outside the " << f.image.cols << "x"
          << f.image.rows << " frame: the centre must be inside it and 0 < r < " << diagonal
          << " px.";
        throw CalibrationInputError(s.str());
      }
    }
  }
}

CalibrationResult Calibrate(const Engine::Options& start,
                            const std::vector<LabelledFrame>& labelled, const FrameSource& clip,
                            const CalibrationOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  options.Validate();
  start.Validate();
  std::vector<int> fit_ids, check_ids;
  SplitFitCheck(static_cast<int>(labelled.size()), options.fit_share, options.seed, &fit_ids,
                &check_ids);
  CheckLabelsInsideFrame(labelled);

  CalibrationResult result;
  result.options = start;
  CalibrationSummary& summary = result.summary;
  std::vector<cv::Mat> fit_frames, check_frames;
  std::vector<std::vector<Circle>> fit_circles, check_circles;
  Gather(labelled, fit_ids, &fit_frames, &fit_circles, &summary.fit_frames);
  Gather(labelled, check_ids, &check_frames, &check_circles, &summary.check_frames);
  summary.check_before =
      ScoreDetection(start.detection, check_frames, check_circles, options.detection.error);

  MarkerDetector::Options& detection = result.options.detection;
  if (options.fit_signature) {
    HsvSignatureFitOptions so = options.signature;
    so.seed = options.seed;
    summary.signature = FitHsvSignature(fit_frames, fit_circles, detection.hsv.signature, so);
    summary.signature_fitted = true;
    summary.iterations += summary.signature.iterations;
    detection.hsv.signature = summary.signature.signature;
    // One signature now describes every marker colour seen.
    detection.hsv.extra_signatures.clear();
  }
  if (options.fit_detection) {
    summary.detection =
        SearchHoughParameters(detection, fit_frames, fit_circles, options.detection);
    summary.detection_fitted = true;
    summary.iterations += summary.detection.pattern_iterations + summary.detection.ceres_iterations;
    const double score_shift = summary.detection.options.min_score - detection.min_score;
    detection = summary.detection.options;
    // The engine's own acceptance thresholds are on the same score scale: move them with it.
    Engine::Options& e = result.options;
    e.min_detection_score = std::clamp(e.min_detection_score + score_shift, 0.0, 1.0);
    e.min_reacquire_score = std::clamp(e.min_reacquire_score + score_shift, 0.0, 1.0);
  }
  summary.check_after =
      ScoreDetection(detection, check_frames, check_circles, options.detection.error);

  if (options.fit_noise && clip) {
    // Track from the earliest labelled frame with a visible marker.
    const LabelledFrame* first = nullptr;
    for (const LabelledFrame& f : labelled) {
      if (!LabelCircles(f).empty() && (first == nullptr || f.frame_index < first->frame_index))
        first = &f;
    }
    std::vector<MeasuredTrack> tracks;
    if (first != nullptr) tracks = MeasureTracks(result.options, *first, clip, options);
    summary.noise_tracks = static_cast<int>(tracks.size());
    KalmanNoiseFitOptions no = options.noise;
    no.start_filter = result.options.filter;
    no.start_position_sigma_px = std::max(result.options.min_position_sigma_px, 0.1);
    no.start_radius_sigma_px = no.start_position_sigma_px;
    try {
      summary.noise = FitKalmanNoise(tracks, no);
      summary.noise_fitted = true;
      summary.iterations += summary.noise.iterations;
      if (options.apply_noise) {
        result.options.filter.position_accel_psd = summary.noise.position_accel_psd;
        result.options.filter.radius_accel_psd = summary.noise.radius_accel_psd;
        result.options.min_position_sigma_px = summary.noise.position_sigma_px;
      } else {
        summary.message = "Kalman noise fitted and reported, not applied (apply_noise is off).";
      }
    } catch (const std::invalid_argument& e) {
      summary.message = std::string("Kalman noise kept: ") + e.what();
    }
  } else if (options.fit_noise) {
    summary.message = "Kalman noise kept: no clip to measure a trajectory on.";
  }
  result.options.Validate();
  summary.total_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

std::vector<LabelledFrame> LoadLabelledFrames(const std::string& video,
                                              const std::string& annotations_csv) {
  const std::vector<GroundTruthRow> rows = ReadGroundTruthCsv(annotations_csv);
  std::map<std::int64_t, std::vector<GroundTruthRow>> by_frame;
  for (const GroundTruthRow& row : rows) by_frame[row.frame].push_back(row);
  if (static_cast<int>(by_frame.size()) < kMinLabelledFrames) {
    throw CalibrationInputError(
        annotations_csv + ": calibration needs at least " + std::to_string(kMinLabelledFrames) +
        " annotated frames (some to fit, at least one to check the result), but the file labels " +
        std::to_string(by_frame.size()) + ".");
  }
  std::unique_ptr<VideoSource> source;
  try {
    source = VideoSource::Open(video);
  } catch (const std::exception& e) {
    throw CalibrationInputError("cannot open the video: " + std::string(e.what()));
  }
  std::vector<LabelledFrame> labelled;
  const FrameSource next = ClipFrames(source.get());
  cv::Mat frame;
  std::int64_t index = 0, frames_read = 0;
  double time_s = 0;
  auto wanted = by_frame.begin();
  while (wanted != by_frame.end() && next(&frame, &index, &time_s)) {
    ++frames_read;
    if (index < wanted->first) continue;
    if (wanted->first < index) {
      throw CalibrationInputError("annotated frame " + std::to_string(wanted->first) +
                                  " could not be read from " + source->Description() + ".");
    }
    LabelledFrame f;
    f.frame_index = index;
    f.time_s = time_s;
    f.image = frame.clone();
    f.markers = wanted->second;
    labelled.push_back(std::move(f));
    ++wanted;
  }
  if (wanted != by_frame.end()) {
    throw CalibrationInputError(annotations_csv + ": frame " + std::to_string(wanted->first) +
                                " is annotated, but the video " + source->Description() +
                                " ends after " +
                                std::to_string(std::max<std::int64_t>(index + 1, frames_read)) +
                                " frames (last index " + std::to_string(index) + ").");
  }
  CheckLabelsInsideFrame(labelled);
  return labelled;
}

std::string CalibrationSummary::BriefReport() const {
  std::ostringstream s;
  s << std::setprecision(4);
  s << "Sphere calibration: " << fit_frames.size() << " fit frames, " << check_frames.size()
    << " check frames\n";
  if (signature_fitted) {
    const HsvSignature& g = signature.signature;
    s << "Signature  H " << g.hue_min << ".." << g.hue_max << " S " << g.sat_min << ".."
      << g.sat_max << " V " << g.val_min << ".." << g.val_max
      << (signature.gray_marker ? " (gray)" : "") << ", cross-entropy " << signature.initial_cost
      << " -> " << signature.final_cost << ", pixel error "
      << Percent(signature.reference_error_rate) << " -> " << Percent(signature.fitted_error_rate)
      << ", " << signature.iterations << " iterations\n";
  }
  if (detection_fitted) {
    const MarkerDetector::Options& o = detection.options;
    s << "Detection  source " << ToString(o.source) << ", hough " << ToString(o.hough.method)
      << " dp " << o.hough.dp << " canny " << o.hough.canny_threshold << " acc "
      << o.hough.accumulator_threshold << " blur " << o.hough.blur_sigma_px << ", min_score "
      << o.min_score << "; fit error " << detection.before.error << " -> " << detection.after.error
      << ", " << detection.evaluations << " evaluations\n";
  }
  s << "Check set  error " << check_before.error << " -> " << check_after.error << ", recall "
    << Percent(check_before.recall) << " -> " << Percent(check_after.recall) << ", false "
    << check_before.false_detections << " -> " << check_after.false_detections << "\n";
  if (noise_fitted) {
    s << "Noise      q_pos " << noise.position_accel_psd << " q_r " << noise.radius_accel_psd
      << " sigma_pos " << noise.position_sigma_px << " sigma_r " << noise.radius_sigma_px
      << " px, NLL/innovation " << noise.initial_nll << " -> " << noise.final_nll << " over "
      << noise.innovations << " innovations in " << noise_tracks << " tracks\n";
  }
  if (!message.empty()) s << "Note       " << message << "\n";
  s << "Iterations " << iterations << ", time " << std::setprecision(3) << total_time_s << " s\n";
  return s.str();
}

std::string CalibrationSummary::ToJson() const {
  std::ostringstream s;
  s << std::setprecision(8);
  auto list = [&](const std::vector<std::int64_t>& v) {
    s << "[";
    for (std::size_t i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i];
    s << "]";
  };
  s << "{\"fit_frames\": ";
  list(fit_frames);
  s << ", \"check_frames\": ";
  list(check_frames);
  s << ", \"check_before\": " << JsonScore(check_before)
    << ", \"check_after\": " << JsonScore(check_after);
  if (signature_fitted) {
    const HsvSignature& g = signature.signature;
    s << ", \"signature\": {\"hue_min\": " << g.hue_min << ", \"hue_max\": " << g.hue_max
      << ", \"sat_min\": " << g.sat_min << ", \"sat_max\": " << g.sat_max
      << ", \"val_min\": " << g.val_min << ", \"val_max\": " << g.val_max
      << ", \"gray\": " << (signature.gray_marker ? "true" : "false")
      << ", \"initial_cost\": " << signature.initial_cost
      << ", \"final_cost\": " << signature.final_cost
      << ", \"iterations\": " << signature.iterations << "}";
  }
  if (detection_fitted) {
    s << ", \"detection\": {\"fit_before\": " << JsonScore(detection.before)
      << ", \"fit_after\": " << JsonScore(detection.after)
      << ", \"evaluations\": " << detection.evaluations << ", \"choices\": [";
    for (std::size_t i = 0; i < detection.choices.size(); ++i) {
      s << (i ? ", " : "") << "\"" << JsonEscape(detection.choices[i].ToString()) << "\"";
    }
    s << "]}";
  }
  if (noise_fitted) {
    s << ", \"noise\": {\"position_accel_psd\": " << noise.position_accel_psd
      << ", \"radius_accel_psd\": " << noise.radius_accel_psd
      << ", \"position_sigma_px\": " << noise.position_sigma_px
      << ", \"radius_sigma_px\": " << noise.radius_sigma_px
      << ", \"initial_nll\": " << noise.initial_nll << ", \"final_nll\": " << noise.final_nll
      << ", \"innovations\": " << noise.innovations << ", \"tracks\": " << noise_tracks << "}";
  }
  s << ", \"iterations\": " << iterations << ", \"total_time_s\": " << total_time_s
    << ", \"message\": \"" << JsonEscape(message) << "\"}";
  return s.str();
}

}  // namespace sphere
