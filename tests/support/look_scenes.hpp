// Scenes whose look differs from the defaults (issue 8's held-out looks), shared by the
// calibration tests.
#pragma once

#include <cstdint>
#include <string>

#include "sphere/synthetic_scene.hpp"

namespace sphere::testing {

// `look` is one of "lowlight", "overexposed", "coloured" (orange markers) or "background" (a
// light gray-green wall); any other name gives the athlete preset as it is.
inline synth::SceneOptions LookScene(const std::string& look, int frames, std::uint64_t seed) {
  if (look == "lowlight") return synth::PresetOptions("lowlight", frames, seed);
  synth::SceneOptions o = synth::PresetOptions("athlete", frames, seed);
  if (look == "overexposed") {
    o.gain = 2.0;
  } else if (look == "coloured") {
    for (synth::MarkerSpec& m : o.markers) m.albedo_bgr = cv::Vec3d(0.08, 0.35, 0.85);  // orange
  } else if (look == "background") {
    o.clutter.base_bgr = cv::Vec3d(0.55, 0.58, 0.50);  // light gray-green wall
    o.clutter.texture_amplitude = 0.12;
  }
  return o;
}

}  // namespace sphere::testing
