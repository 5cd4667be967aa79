// Calibration cost (issue 8 budget): calibrating a 960-frame 848x480 clip from 30 labelled
// frames <= 60 s, everything on (signature, detection search, noise fit on the tracked
// trajectory). Frames are rendered once before timing; the clip source hands out the frames the
// noise fit reads (max_noise_frames after the first label), as a video reader would.
#include <map>

#include <benchmark/benchmark.h>

#include "sphere/calibration.hpp"
#include "sphere/synthetic_scene.hpp"

namespace sphere {
namespace {

constexpr int kClipFrames = 960;
constexpr int kLabelledFrames = 30;
constexpr double kBudgetS = 60.0;

struct Setup {
  std::vector<LabelledFrame> labelled;
  std::vector<cv::Mat> frames;  // 0 .. last frame the noise fit reads
  std::vector<double> times_s;
};

synth::SceneOptions Scene() { return synth::PresetOptions("lowlight", kClipFrames, 21); }

const std::vector<LabelledFrame>& Labelled() {
  static const std::vector<LabelledFrame> labelled = [] {
    std::vector<LabelledFrame> out;
    const synth::SceneRenderer renderer(Scene());
    const int step = kClipFrames / kLabelledFrames;
    for (int k = 0; k < kLabelledFrames; ++k) {
      LabelledFrame f;
      f.frame_index = k * step + step / 2;
      f.time_s = renderer.FrameTime(static_cast<int>(f.frame_index));
      std::vector<GroundTruthRow> truth;
      renderer.Render(static_cast<int>(f.frame_index), &f.image, &truth);
      for (const GroundTruthRow& row : truth)
        if (row.visible >= 0.5) f.markers.push_back(row);
      out.push_back(std::move(f));
    }
    return out;
  }();
  return labelled;
}

const Setup& LowlightSetup() {
  static const Setup setup = [] {
    Setup s;
    s.labelled = Labelled();
    const synth::SceneRenderer renderer(Scene());
    const int step = kClipFrames / kLabelledFrames;
    const int streamed = step / 2 + CalibrationOptions{}.max_noise_frames + 2;
    for (int i = 0; i < streamed; ++i) {
      cv::Mat frame;
      std::vector<GroundTruthRow> truth;
      renderer.Render(i, &frame, &truth);
      s.frames.push_back(frame);
      s.times_s.push_back(renderer.FrameTime(i));
    }
    return s;
  }();
  return setup;
}

void BM_Calibrate960FramesFrom30Labels(benchmark::State& state) {
  const Setup& s = LowlightSetup();
  CalibrationSummary last;
  for (auto _ : state) {
    std::size_t next = 0;
    const FrameSource clip = [&](cv::Mat* frame, std::int64_t* index, double* time_s) {
      if (next >= s.frames.size()) return false;
      *frame = s.frames[next];
      *index = static_cast<std::int64_t>(next);
      *time_s = s.times_s[next];
      ++next;
      return true;
    };
    last = Calibrate(Engine::Options{}, s.labelled, clip, {}).summary;
    benchmark::DoNotOptimize(last);
  }
  state.counters["budget_s"] = kBudgetS;
  state.counters["check_recall"] = last.check_after.recall;
  state.counters["evaluations"] = last.detection.evaluations;
}
BENCHMARK(BM_Calibrate960FramesFrom30Labels)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace
}  // namespace sphere

namespace sphere {
namespace {

// One error-function evaluation on one labelled frame, per discrete choice: what the search's
// cost is made of. Args: source (0 hsv, 1 hough, 2 both), method (0 gradient, 1 alt),
// full-frame downscale.
void BM_ScoreDetectionOneFrame(benchmark::State& state) {
  const std::vector<LabelledFrame>& labelled = Labelled();
  MarkerDetector::Options o;
  o.source = state.range(0) == 0   ? DetectorSource::kHsv
             : state.range(0) == 1 ? DetectorSource::kHough
                                   : DetectorSource::kBoth;
  o.hough.method = state.range(1) == 0 ? HoughMethod::kGradient : HoughMethod::kGradientAlt;
  o.full_frame_downscale = static_cast<int>(state.range(2));
  std::vector<cv::Mat> frames{labelled[3].image};
  std::vector<std::vector<Circle>> circles(1);
  for (const GroundTruthRow& row : labelled[3].markers) circles[0].push_back(row.circle);
  for (auto _ : state) benchmark::DoNotOptimize(ScoreDetection(o, frames, circles));
}
BENCHMARK(BM_ScoreDetectionOneFrame)
    ->Args({0, 0, 1})
    ->Args({0, 0, 2})
    ->Args({1, 0, 1})
    ->Args({1, 0, 2})
    ->Args({1, 1, 1})
    ->Args({2, 0, 1})
    ->Args({2, 0, 2})
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace sphere
