// Argument checks shared by the detectors (per-call programmer errors, not per-frame outcomes).
#pragma once

#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>

#include "sphere/frame_format.hpp"

namespace sphere::internal {

// Throws std::invalid_argument when `frame` is unusable or `roi` is empty or not inside it.
inline void CheckFrameAndRoi(const char* who, const cv::Mat& frame, const cv::Rect& roi) {
  const std::string problem = DescribeFrameProblem(frame);
  if (!problem.empty()) throw std::invalid_argument(std::string(who) + ": " + problem + ".");
  const cv::Rect whole(0, 0, frame.cols, frame.rows);
  if (roi.width <= 0 || roi.height <= 0 || (roi & whole) != roi) {
    throw std::invalid_argument(
        std::string(who) + ": roi (x=" + std::to_string(roi.x) + ", y=" + std::to_string(roi.y) +
        ", w=" + std::to_string(roi.width) + ", h=" + std::to_string(roi.height) +
        ") must be non-empty and inside the " + std::to_string(frame.cols) + "x" +
        std::to_string(frame.rows) + " frame.");
  }
}

// "field is value; rule." as std::invalid_argument.
template <typename T>
[[noreturn]] void ThrowOption(const char* field, T value, const char* rule) {
  throw std::invalid_argument(std::string(field) + " is " + std::to_string(value) + "; " + rule +
                              ".");
}

}  // namespace sphere::internal
