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

const Setup& LowlightSetup() {
  static const Setup setup = [] {
    Setup s;
    const synth::SceneRenderer renderer(synth::PresetOptions("lowlight", kClipFrames, 21));
    const int step = kClipFrames / kLabelledFrames;
    const int streamed = step / 2 + CalibrationOptions{}.max_noise_frames + 2;
    for (int i = 0; i < streamed; ++i) {
      cv::Mat frame;
      std::vector<GroundTruthRow> truth;
      renderer.Render(i, &frame, &truth);
      s.frames.push_back(frame);
      s.times_s.push_back(renderer.FrameTime(i));
    }
    for (int k = 0; k < kLabelledFrames; ++k) {
      LabelledFrame f;
      f.frame_index = k * step + step / 2;
      f.time_s = renderer.FrameTime(static_cast<int>(f.frame_index));
      std::vector<GroundTruthRow> truth;
      renderer.Render(static_cast<int>(f.frame_index), &f.image, &truth);
      for (const GroundTruthRow& row : truth)
        if (row.visible >= 0.5) f.markers.push_back(row);
      s.labelled.push_back(std::move(f));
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
