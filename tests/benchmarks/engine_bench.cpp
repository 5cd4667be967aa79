// Engine step cost (design.md budgets): ROI path <= 0.25 ms per marker, <= 1.5 ms for 6
// markers; full-frame acquisition at 848x480 <= 5 ms. Frames are rendered once, then the engine
// runs over them in a loop (re-initialised when the clip wraps around, outside the timing).
#include <benchmark/benchmark.h>

#include "sphere/engine.hpp"
#include "sphere/synthetic_scene.hpp"

namespace sphere {
namespace {

struct Clip {
  std::vector<cv::Mat> frames;
  std::vector<double> times_s;
  std::vector<std::vector<GroundTruthRow>> truth;
};

const Clip& AthleteClip() {
  static const Clip clip = [] {
    Clip c;
    synth::SceneRenderer renderer(synth::PresetOptions("athlete", 240, 7));
    c.frames.resize(renderer.FrameCount());
    c.truth.resize(renderer.FrameCount());
    for (int i = 0; i < renderer.FrameCount(); ++i) {
      renderer.Render(i, &c.frames[i], &c.truth[i]);
      c.times_s.push_back(renderer.FrameTime(i));
    }
    return c;
  }();
  return clip;
}

void InitOn(Engine* engine, const Clip& clip, int markers) {
  std::vector<Circle> circles;
  std::vector<int> ids;
  for (const GroundTruthRow& row : clip.truth[0]) {
    if (static_cast<int>(circles.size()) == markers) break;
    circles.push_back(row.circle);
    ids.push_back(row.id);
  }
  engine->Init(clip.frames[0], clip.times_s[0], circles, ids);
}

void BM_EngineStep(benchmark::State& state) {
  const int markers = static_cast<int>(state.range(0));
  const bool use_tracker = state.range(1) != 0;
  const Clip& clip = AthleteClip();
  Engine::Options options;
  options.use_tracker = use_tracker;
  auto engine = Engine::Create(options);
  InitOn(engine.get(), clip, markers);
  std::size_t i = 1;
  for (auto _ : state) {
    if (i == clip.frames.size()) {
      state.PauseTiming();
      InitOn(engine.get(), clip, markers);
      i = 1;
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize(engine->Process(clip.frames[i], clip.times_s[i]));
    ++i;
  }
  state.counters["markers"] = markers;
  state.counters["budget_ms"] = markers == 1 ? 0.25 : 1.5;
}
BENCHMARK(BM_EngineStep)
    ->ArgsProduct({{1, 6}, {0, 1}})
    ->ArgNames({"markers", "tracker"})
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

// A marker that is not where it was started (a non-marker acquired, a marker hidden for
// good) coasts for max_coast_s with a search window growing to max_search_half_px, then is
// lost and searched for every few frames. Its wide search must not cost a full-range Hough
// every frame (issue 6, session 3): per frame at most the 6-marker step budget. Measured:
// on these raw frames main 0af5024 and the radius-banded search both take ~0.47 ms CPU per
// frame; through H.264 (sphere_tracker /tmp/evalp/athlete.mp4 --init "470,330,11", seed
// 2019, 240 frames) 2.74 s CPU on main and 0.54 s with the bands. Why the raw frames do not
// show it was not measured (the codec's artefacts around the spokes are the likely cause).
void BM_CoastingMarkerWideSearch(benchmark::State& state) {
  const Clip& clip = AthleteClip();
  Engine::Options options;
  auto engine = Engine::Create(options);
  // Over the wheel, where no marker is: clutter fills the growing window.
  const std::vector<Circle> nowhere = {{470.0, 330.0, 11.0}};
  // The whole clip: it coasts, is lost and searched for, and is taken back on clutter.
  const std::size_t coast_frames = clip.frames.size();
  engine->Init(clip.frames[0], clip.times_s[0], nowhere);
  std::size_t i = 1;
  for (auto _ : state) {
    if (i == coast_frames) {
      state.PauseTiming();
      engine->Init(clip.frames[0], clip.times_s[0], nowhere);
      i = 1;
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize(engine->Process(clip.frames[i], clip.times_s[i]));
    ++i;
  }
  state.counters["budget_ms"] = 1.5;
}
BENCHMARK(BM_CoastingMarkerWideSearch)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

void BM_FullFrameAcquisition(benchmark::State& state) {
  const Clip& clip = AthleteClip();
  auto engine = Engine::Create({});
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(engine->Acquire(clip.frames[i], clip.times_s[i], 6));
    i = (i + 1) % clip.frames.size();
  }
  state.counters["budget_ms"] = 5.0;
}
BENCHMARK(BM_FullFrameAcquisition)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

}  // namespace
}  // namespace sphere
