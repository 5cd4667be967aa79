// Fuzzes MarkerDetector::Detect on arbitrary images. The first 12 bytes choose the frame's size
// (8..135 px a side), its type (gray, BGR, BGRA 8-bit, or 16-bit BGR, which Detect may refuse
// with std::invalid_argument or convert), the region of interest (always inside the frame), the
// detector source and an optional prior; the remaining bytes are the pixels, repeated to fill the
// frame. Any frame must give finite, best-first candidates (at most max_candidates), never a crash,
// a hang or an exception. The detectors live across inputs, as in the engine, so their scratch
// buffers see frames of every size one after another.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <stdexcept>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/marker_detector.hpp"

namespace {

constexpr std::size_t kHeaderBytes = 12;

sphere::MarkerDetector& DetectorFor(int source) {
  auto make = [](sphere::DetectorSource s, bool full_frame_hough) {
    sphere::MarkerDetector::Options options;
    options.source = s;
    options.full_frame_hough = full_frame_hough;
    return sphere::MarkerDetector(options);
  };
  static sphere::MarkerDetector detectors[] = {
      make(sphere::DetectorSource::kHsv, false), make(sphere::DetectorSource::kHough, false),
      make(sphere::DetectorSource::kBoth, false), make(sphere::DetectorSource::kBoth, true)};
  return detectors[source % 4];
}

[[noreturn]] void Fail(const char* what) {
  std::fprintf(stderr, "detector_fuzzer: %s\n", what);
  std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < kHeaderBytes) return 0;
  const int width = 8 + data[0] % 128;
  const int height = 8 + data[1] % 128;
  static const int kTypes[] = {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC3};
  const int type = kTypes[data[2] % 4];
  const bool full_frame = (data[3] & 1) != 0;
  const int roi_x = full_frame ? 0 : data[4] % width;
  const int roi_y = full_frame ? 0 : data[5] % height;
  const int roi_w = full_frame ? width : 1 + data[6] % (width - roi_x);
  const int roi_h = full_frame ? height : 1 + data[7] % (height - roi_y);
  std::optional<sphere::Circle> prior;
  if ((data[3] & 2) != 0) {
    prior = sphere::Circle{data[8] * width / 255.0, data[9] * height / 255.0, 1.0 + data[10] % 60};
  }
  const double prior_sigma_px = 0.5 + data[11] % 32;
  const int source = (data[3] >> 2) & 3;

  cv::Mat frame(height, width, type);
  const std::size_t pixel_bytes = size - kHeaderBytes;
  std::uint8_t* out = frame.data;
  const std::size_t frame_bytes = frame.total() * frame.elemSize();
  for (std::size_t i = 0; i < frame_bytes; ++i) {
    out[i] = pixel_bytes == 0 ? 0 : data[kHeaderBytes + i % pixel_bytes];
  }

  sphere::MarkerDetector& detector = DetectorFor(source);
  std::vector<sphere::CircleCandidate> candidates;
  try {
    detector.Detect(frame, cv::Rect(roi_x, roi_y, roi_w, roi_h), prior, prior_sigma_px,
                    &candidates);
  } catch (const std::invalid_argument&) {
    if (frame.depth() == CV_8U) Fail("an 8-bit gray, BGR or BGRA frame was refused");
    return 0;
  }
  if (candidates.size() > static_cast<std::size_t>(detector.options().max_candidates)) {
    Fail("more candidates than max_candidates");
  }
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    const sphere::CircleCandidate& c = candidates[i];
    if (!std::isfinite(c.circle.cx) || !std::isfinite(c.circle.cy) || !std::isfinite(c.circle.r) ||
        !(c.circle.r > 0) || !std::isfinite(c.score)) {
      Fail("a candidate with a non-finite or non-positive value");
    }
    if (i > 0 && c.score > candidates[i - 1].score) Fail("candidates are not best first");
  }
  return 0;
}
