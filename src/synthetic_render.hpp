// Internal to sphere_synthetic: the background and per-frame rendering behind SceneRenderer.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/types.hpp"

namespace sphere::synth::internal {

// The static part of the scene (texture, clutter, static distractors) as CV_32FC3 radiance,
// already blurred by the lens PSF.
cv::Mat RenderBackground(const SceneOptions& options);

// One frame over `background`: limbs, moving distractors, markers, occluders, then the camera.
void RenderFrame(const SceneOptions& options, const cv::Mat& background, int frame_index,
                 double mid_exposure_s, cv::Mat* bgr, std::vector<GroundTruthRow>* truth);

}  // namespace sphere::synth::internal
