// The percentile box of labelled marker pixels behind EstimateSignature, before its allowance
// for changing light: the start of the calibration's signature fit (hsv_signature_fit.cpp),
// which learns the window from the marker's surroundings itself and wants the start on the data.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "sphere/hsv_detector.hpp"
#include "sphere/types.hpp"

namespace sphere::internal {

// As EstimateSignature (same arguments and exceptions) without widening a coloured marker's
// S and V windows; `gray_marker` is set when the pixels are mostly unsaturated (the hue range
// is then the full circle and sat_min 0).
HsvSignature PercentileSignature(const std::vector<cv::Mat>& frames,
                                 const std::vector<std::vector<Circle>>& circles, double coverage,
                                 bool* gray_marker);

}  // namespace sphere::internal
