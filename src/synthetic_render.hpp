// Internal to sphere_synthetic: the background and per-frame rendering behind SceneRenderer.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/types.hpp"

namespace sphere::synth::internal {

// The static part of the scene (texture, clutter, static distractors) as CV_32FC3 radiance,
// already blurred by the lens PSF.
cv::Mat RenderBackground(const SceneOptions& options);

// One frame over `background`: limbs, moving distractors, markers, occluders, then the camera.
// background_id identifies the background's content (unique per SceneRenderer) so a per-thread
// working copy can be reused across calls.
void RenderFrame(const SceneOptions& options, const cv::Mat& background,
                 std::uint64_t background_id, int frame_index, double mid_exposure_s, cv::Mat* bgr,
                 std::vector<GroundTruthRow>* truth);

}  // namespace sphere::synth::internal
