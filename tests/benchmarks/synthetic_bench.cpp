// Rendering speed of the synthetic renderer. Budget (issue 3): a 960-frame 848x480 clip in
// < 30 s, i.e. < 31.25 ms per frame, rendering only (encoding is measured separately).
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "sphere/synthetic_scene.hpp"

namespace {

constexpr int kClipFrames = 960;
constexpr double kClipBudget_s = 30.0;

void BM_RenderFrame(benchmark::State& state, const std::string& preset) {
  const sphere::synth::SceneRenderer renderer(sphere::synth::PresetOptions(preset, kClipFrames, 1));
  cv::Mat bgr;
  std::vector<sphere::GroundTruthRow> truth;
  int frame = 0;
  for (auto _ : state) {
    renderer.Render(frame, &bgr, &truth);
    frame = (frame + 37) % kClipFrames;
    benchmark::DoNotOptimize(bgr.data);
  }
  state.counters["budget_ms_per_frame"] = 1000.0 * kClipBudget_s / kClipFrames;
}

// The whole 960-frame athlete clip, construction (background) included; one iteration.
void BM_RenderAthleteClip960(benchmark::State& state) {
  cv::Mat bgr;
  std::vector<sphere::GroundTruthRow> truth;
  for (auto _ : state) {
    const sphere::synth::SceneRenderer renderer(
        sphere::synth::PresetOptions("athlete", kClipFrames, 1));
    for (int i = 0; i < renderer.FrameCount(); ++i) {
      renderer.Render(i, &bgr, &truth);
      benchmark::DoNotOptimize(bgr.data);
    }
  }
  state.counters["budget_s"] = kClipBudget_s;
}

}  // namespace

BENCHMARK_CAPTURE(BM_RenderFrame, athlete, std::string("athlete"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RenderFrame, fast, std::string("fast"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RenderFrame, approach, std::string("approach"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RenderFrame, occlusion, std::string("occlusion"))
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderAthleteClip960)->Unit(benchmark::kSecond)->Iterations(1);
