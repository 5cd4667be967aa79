// The engine against OpenCV's KCF, CSRT, MedianFlow, Boosting, MOSSE and MIL on every synthetic
// preset, all initialised from frame-0 ground truth (OTB one-pass evaluation) and scored by the
// same Evaluate(). Issue 6: the engine beats each of them in precision@2px and failure events.
#include <iomanip>
#include <iostream>

#include <gtest/gtest.h>

#include "sphere/engine.hpp"
#include "sphere/metrics.hpp"
#include "sphere/peer_trackers.hpp"
#include "support/engine_run.hpp"
#include "support/rendered_sequence.hpp"

namespace sphere {
namespace {

constexpr int kFramesPerPreset = 120;  // 0.5 s at 240 fps: the peers are slow
constexpr std::uint64_t kSeed = 2019;

SequenceMetrics RunOurs(const testing::RenderedSequence& seq) {
  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);
  SequenceMetrics m = Evaluate(seq.truth, testing::TrackRestOfSequence(*engine, seq));
  m.name = "sphere engine";
  return m;
}

SequenceMetrics RunOpenCv(PeerKind kind, const testing::RenderedSequence& seq) {
  std::vector<GroundTruthRow> first;
  for (const GroundTruthRow& g : seq.truth)
    if (g.frame == 0 && g.visible > 0.5) first.push_back(g);
  const FrameSource frames = [&](int i, cv::Mat* bgr) {
    if (i >= static_cast<int>(seq.frames.size())) return false;
    *bgr = seq.frames[i];
    return true;
  };
  SequenceMetrics m = Evaluate(seq.truth, RunPeer(kind, frames, seq.fps, first));
  m.name = std::string("OpenCV ") + ToString(kind);
  return m;
}

class EngineVsPeersTest : public ::testing::TestWithParam<std::string> {};

TEST_P(EngineVsPeersTest, EngineBeatsEveryOpenCvTracker) {
  const testing::RenderedSequence seq = testing::RenderPreset(GetParam(), kFramesPerPreset, kSeed);
  std::vector<SequenceMetrics> runs{RunOurs(seq)};
  for (PeerKind kind : AllPeerKinds()) runs.push_back(RunOpenCv(kind, seq));
  std::cout << "preset " << GetParam() << "\n" << FormatTable(runs);
  const SequenceMetrics& ours = runs.front();
  for (std::size_t i = 1; i < runs.size(); ++i) {
    const SequenceMetrics& peer = runs[i];
    EXPECT_GE(ours.precision_at_2px, peer.precision_at_2px) << peer.name;
    EXPECT_LE(ours.failure_events, peer.failure_events) << peer.name;
    // Ties at a perfect score are possible on easy presets; then we must still be more exact.
    const bool strictly_better = ours.precision_at_2px > peer.precision_at_2px ||
                                 ours.failure_events < peer.failure_events ||
                                 ours.precision_at_1px > peer.precision_at_1px;
    EXPECT_TRUE(strictly_better) << peer.name << " ties the engine on every figure";
  }
}

INSTANTIATE_TEST_SUITE_P(Presets, EngineVsPeersTest,
                         ::testing::Values("athlete", "approach", "occlusion", "fast", "brightness",
                                           "distractors", "exits", "lowlight"),
                         [](const auto& info) { return info.param; });

}  // namespace
}  // namespace sphere
