#include "sphere/frame_format.hpp"

#include <opencv2/imgproc.hpp>

namespace sphere {

std::string DescribeFrameProblem(const cv::Mat& frame) {
  if (frame.empty()) return "frame is empty";
  if (frame.dims != 2) return "frame has " + std::to_string(frame.dims) + " dimensions; expected 2";
  const int depth = frame.depth();
  if (depth != CV_8U && depth != CV_16U) {
    return "frame has pixel depth " + std::to_string(depth) +
           "; expected 8-bit (CV_8U) or 16-bit (CV_16U) unsigned";
  }
  const int channels = frame.channels();
  if (channels != 1 && channels != 3 && channels != 4) {
    return "frame has " + std::to_string(channels) +
           " channels; expected 1 (gray), 3 (BGR) or 4 (BGRA)";
  }
  return {};
}

namespace {
// Returns an 8-bit view of `frame`, converting 16-bit input into `scratch`.
const cv::Mat& As8Bit(const cv::Mat& frame, cv::Mat* scratch) {
  if (frame.depth() == CV_8U) return frame;
  frame.convertTo(*scratch, CV_8U, 1.0 / 256.0);
  return *scratch;
}
}  // namespace

void ToBgr8(const cv::Mat& frame, cv::Mat* bgr) {
  thread_local cv::Mat scratch;
  const cv::Mat& src = As8Bit(frame, &scratch);
  switch (src.channels()) {
    case 1:
      cv::cvtColor(src, *bgr, cv::COLOR_GRAY2BGR);
      break;
    case 4:
      cv::cvtColor(src, *bgr, cv::COLOR_BGRA2BGR);
      break;
    default:
      if (&src != bgr) src.copyTo(*bgr);
      break;
  }
}

void ToGray8(const cv::Mat& frame, cv::Mat* gray) {
  thread_local cv::Mat scratch;
  const cv::Mat& src = As8Bit(frame, &scratch);
  switch (src.channels()) {
    case 3:
      cv::cvtColor(src, *gray, cv::COLOR_BGR2GRAY);
      break;
    case 4:
      cv::cvtColor(src, *gray, cv::COLOR_BGRA2GRAY);
      break;
    default:
      if (&src != gray) src.copyTo(*gray);
      break;
  }
}

}  // namespace sphere
