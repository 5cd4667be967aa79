#include "sphere/synthetic_scene.hpp"

#include <gtest/gtest.h>

namespace sphere::synth {
namespace {
TEST(SceneRenderer, Renders) {
  SceneRenderer renderer(PresetOptions("athlete", 10, 1));
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  renderer.Render(0, &bgr, &truth);
  EXPECT_EQ(truth.size(), 6u);
}
}  // namespace
}  // namespace sphere::synth
