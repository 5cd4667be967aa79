// Which frames the engine accepts, and conversion of them to the two layouts the components
// work on (8-bit BGR for colour, 8-bit gray for edges and tracking).
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace sphere {

// Empty string when `frame` is usable: non-empty, 2-D, 1, 3 or 4 channels, 8 or 16 bits
// unsigned. Otherwise one sentence saying what is wrong, e.g.
// "frame has 2 channels; expected 1 (gray), 3 (BGR) or 4 (BGRA)".
std::string DescribeFrameProblem(const cv::Mat& frame);

// Converts a usable frame to 8-bit BGR in `bgr` (reusing its buffer). 16-bit input is scaled
// by 1/256. Gray is replicated. `frame` must satisfy DescribeFrameProblem(frame).empty().
void ToBgr8(const cv::Mat& frame, cv::Mat* bgr);

// Converts a usable frame to 8-bit gray in `gray` (reusing its buffer).
void ToGray8(const cv::Mat& frame, cv::Mat* gray);

}  // namespace sphere
