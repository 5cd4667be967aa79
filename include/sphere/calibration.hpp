// Offline calibration (issue 8): turns a few labelled frames of a lab's own footage into an
// Engine::Options that sphere_tracker reads with --config.
//
//   std::vector<sphere::LabelledFrame> labelled = sphere::LoadLabelledFrames(video, csv);
//   auto source = sphere::VideoSource::Open(video);
//   sphere::CalibrationResult result = sphere::Calibrate(
//       sphere::Engine::Options{}, labelled, sphere::ClipFrames(source.get()), {});
//   sphere::SaveEngineConfig("config.yaml", result.options);
//   std::cout << result.summary.BriefReport();
//
// Steps, each in its own header: the HSV signature (hsv_signature_fit.hpp), the Hough and
// detection parameters (hough_parameter_search.hpp), the Kalman noise (kalman_noise_fit.hpp).
// The labelled frames are split into a fit set and a check set (deterministic by seed); the
// signature and the detection parameters are learned on the fit set, the summary's before/after
// figures are measured on the check set. The noise is learned from the trajectory the
// calibrated detector measures over the clip, started from the first labelled frame.
#pragma once

#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/engine.hpp"
#include "sphere/hough_parameter_search.hpp"
#include "sphere/hsv_signature_fit.hpp"
#include "sphere/kalman_noise_fit.hpp"
#include "sphere/types.hpp"
#include "sphere/video_source.hpp"

namespace sphere {

// Fewer labelled frames leave either the fit or the check set empty.
constexpr int kMinLabelledFrames = 3;

// Bad calibration input (annotations outside the frame or past the end of the video, too few
// labelled frames, a video that cannot be opened). what() says what, where, and what is needed.
class CalibrationInputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One labelled frame: the image and its annotated markers.
struct LabelledFrame {
  std::int64_t frame_index = 0;  // index in the clip
  double time_s = 0.0;           // s, timestamp in the clip
  cv::Mat image;                 // gray, BGR or BGRA
  std::vector<GroundTruthRow> markers;
};

// Streams the clip from its first frame: fills *frame, *frame_index and *time_s and returns
// true, or returns false at the end.
using FrameSource = std::function<bool(cv::Mat* frame, std::int64_t* frame_index, double* time_s)>;

// A FrameSource over `source` (not owned; it must outlive the callback). Damaged frames and gaps
// are skipped.
FrameSource ClipFrames(VideoSource* source);

struct CalibrationOptions {
  double fit_share = 0.7;  // (0, 1): share of labelled frames used for fitting (at least 1 each)
  std::uint64_t seed = 1;  // drives the fit/check split and the pixel sampling
  bool fit_signature = true;
  bool fit_detection = true;
  bool fit_noise = true;  // needs a FrameSource
  // Write the fitted noise into the config. Off by default: on the synthetic athlete motion
  // (not white acceleration) the maximum-likelihood noise is ~30x below the default position
  // noise and lowered the engine's precision@1px (0.982 -> 0.978 in calibration_test); the fit
  // is reported in the summary either way.
  bool apply_noise = false;
  // Frames tracked for the noise fit after the first label, >= 10: 2 s at 240 fps holds thousands
  // of innovations for four parameters; more frames add time, not information.
  int max_noise_frames = 480;
  double max_gap_s = 0.05;  // s, > 0: a marker unmeasured longer than this ends its track
  HsvSignatureFitOptions signature;
  HoughParameterSearchOptions detection;
  KalmanNoiseFitOptions noise;  // start_filter is taken from the starting Engine::Options
  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

struct CalibrationSummary {
  std::vector<std::int64_t> fit_frames;    // frame indices used for fitting
  std::vector<std::int64_t> check_frames;  // frame indices held out
  DetectionScore check_before;             // starting options on the check set
  DetectionScore check_after;              // calibrated options on the check set
  bool signature_fitted = false;
  HsvSignatureFit signature;
  bool detection_fitted = false;
  HoughParameterSearchResult detection;  // its figures are on the fit set
  bool noise_fitted = false;
  KalmanNoiseFit noise;
  int noise_tracks = 0;       // measured tracks the noise was learned from
  int iterations = 0;         // Ceres iterations of all steps + pattern-search polls
  double total_time_s = 0.0;  // s, wall time of Calibrate
  std::string message;        // why a step was skipped, empty when all ran

  // A few lines in the style of ceres::Solver::Summary::BriefReport().
  std::string BriefReport() const;
  // The same figures as a JSON object.
  std::string ToJson() const;
};

struct CalibrationResult {
  Engine::Options options;
  CalibrationSummary summary;
};

// Deterministic split of `count` labelled frames: indices (into the labelled list) of the fit
// and check sets, each sorted, neither empty. Throws CalibrationInputError when count <
// kMinLabelledFrames.
void SplitFitCheck(int count, double fit_share, std::uint64_t seed, std::vector<int>* fit,
                   std::vector<int>* check);

// Calibrates `start` (the starting config, often the defaults). `clip` may be empty (no noise
// fit). Throws CalibrationInputError for fewer than kMinLabelledFrames labelled frames or
// labels outside their frame, std::invalid_argument for invalid options.
CalibrationResult Calibrate(const Engine::Options& start,
                            const std::vector<LabelledFrame>& labelled, const FrameSource& clip,
                            const CalibrationOptions& options = {});

// Reads `annotations_csv` (frame,id,cx,cy,r[,visible]) and the labelled frames of `video` (any
// VideoSource spec). Throws CsvError (with the line) for a malformed annotation file, and
// CalibrationInputError when the video cannot be opened, a label lies outside its frame or on a
// frame past the end of the video, or fewer than kMinLabelledFrames frames carry a label.
std::vector<LabelledFrame> LoadLabelledFrames(const std::string& video,
                                              const std::string& annotations_csv);

// Checks labels against the frame size: centre inside the frame, 0 < r < frame diagonal. Throws
// CalibrationInputError naming the frame, the id and the circle.
void CheckLabelsInsideFrame(const std::vector<LabelledFrame>& labelled);

}  // namespace sphere
