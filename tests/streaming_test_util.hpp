// Shared by the streaming tracker's default and long tests: a processor doing realistic work on
// a synthetic marker sequence, and a simulated camera that pushes at a fixed rate.
#pragma once

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <memory>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"
#include "sphere/frame_result.hpp"
#include "sphere/streaming_tracker.hpp"

namespace sphere::testing {

// 848x480 BGR frames with one bright ball on a textured background, the ball moving on a
// circle, so that the processor has real pixels to work on and its answer can be checked.
struct SyntheticClip {
  std::vector<cv::Mat> frames;
  std::vector<cv::Point2d> centres;
  double radius_px = 12.0;
};

inline SyntheticClip MakeClip(int frame_count) {
  SyntheticClip clip;
  cv::RNG rng(20261212);  // fixed seed
  cv::Mat background(480, 848, CV_8UC3);
  rng.fill(background, cv::RNG::UNIFORM, cv::Scalar::all(20), cv::Scalar::all(90));
  for (int i = 0; i < frame_count; ++i) {
    const double angle = 2.0 * CV_PI * i / frame_count;
    const cv::Point2d centre(424.0 + 200.0 * std::cos(angle), 240.0 + 150.0 * std::sin(angle));
    cv::Mat frame = background.clone();
    constexpr int kShift = 4;  // sub-pixel drawing: 1/16 px
    cv::circle(frame, cv::Point(cvRound(centre.x * 16), cvRound(centre.y * 16)),
               cvRound(clip.radius_px * 16), cv::Scalar(230, 230, 230), cv::FILLED, cv::LINE_AA,
               kShift);
    clip.frames.push_back(frame);
    clip.centres.push_back(centre);
  }
  return clip;
}

// Finds the ball the way a simple detector would: gray, blur, threshold, moments. Its buffers
// are members so that it does what an engine does per frame, about 1 ms at 848x480.
class BrightBallProcessor {
 public:
  void operator()(const cv::Mat& frame, std::int64_t frame_index, double time_s,
                  FrameResult* result) {
    (void)frame_index;
    (void)time_s;
    ToGray8(frame, &gray_);
    cv::GaussianBlur(gray_, blurred_, cv::Size(9, 9), 2.0);
    cv::threshold(blurred_, mask_, 160, 255, cv::THRESH_BINARY);
    const cv::Moments moments = cv::moments(mask_, /*binaryImage=*/true);
    result->markers_requested = 1;
    MarkerState marker;
    marker.id = 0;
    if (moments.m00 > 0) {
      marker.circle.cx = moments.m10 / moments.m00;
      marker.circle.cy = moments.m01 / moments.m00;
      marker.circle.r = std::sqrt(moments.m00 / CV_PI);
      marker.status = MarkerStatus::kMeasured;
      marker.quality = 1.0;
      result->markers_found = 1;
    }
    result->markers.push_back(marker);
  }

 private:
  cv::Mat gray_, blurred_, mask_;
};

struct CameraRun {
  std::int64_t frames = 0;
  std::int64_t not_queued = 0;   // Push returned anything but kQueued
  std::int64_t late_pushes = 0;  // the camera thread itself missed its slot by a whole period
  StreamingTracker::Stats stats;
};

// Pushes `frame_count` frames at `fps` from this thread, as a camera driver would, then
// Stop()s and returns the statistics.
inline CameraRun RunCamera(StreamingTracker* tracker, const SyntheticClip& clip, double fps,
                           std::int64_t frame_count) {
  using Clock = std::chrono::steady_clock;
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / fps));
  CameraRun run;
  run.frames = frame_count;
  const Clock::time_point start = Clock::now() + std::chrono::milliseconds(20);
  for (std::int64_t i = 0; i < frame_count; ++i) {
    const Clock::time_point due = start + period * i;
    std::this_thread::sleep_until(due);
    if (Clock::now() - due > period) ++run.late_pushes;
    const cv::Mat& frame = clip.frames[static_cast<std::size_t>(i) % clip.frames.size()];
    if (tracker->Push(frame, static_cast<double>(i) / fps) !=
        StreamingTracker::PushStatus::kQueued) {
      ++run.not_queued;
    }
  }
  tracker->Stop();
  run.stats = tracker->GetStats();
  return run;
}

struct RealtimeRun {
  CameraRun camera;
  std::int64_t results = 0;
  std::int64_t wrong_results = 0;  // ball not found within 1 px of its true centre
};

// The live scenario: a camera pushing every 1/240 s under kDropAndCount, a processor
// doing ~1 ms of real image work, results by callback. Prints the latencies.
inline RealtimeRun RunRealtimeScenario(std::int64_t frame_count) {
  constexpr double kCameraFps = 240.0;
  constexpr double kMaxCentreErrorPx = 1.0;
  cv::setNumThreads(0);  // the engine works single-threaded on the tracking thread
  const SyntheticClip clip = MakeClip(48);
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kDropAndCount;
  std::atomic<std::int64_t> results{0};
  std::atomic<std::int64_t> wrong{0};
  auto processor = std::make_shared<BrightBallProcessor>();
  StreamingTracker tracker(
      options,
      [processor](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        (*processor)(f, i, t, r);
      },
      [&](const FrameResult& r) {
        ++results;
        const cv::Point2d truth =
            clip.centres[static_cast<std::size_t>(r.frame_index) % clip.centres.size()];
        if (r.markers.empty() || r.markers[0].status != MarkerStatus::kMeasured ||
            std::hypot(r.markers[0].circle.cx - truth.x, r.markers[0].circle.cy - truth.y) >
                kMaxCentreErrorPx) {
          ++wrong;
        }
      });
  RealtimeRun run;
  run.camera = RunCamera(&tracker, clip, kCameraFps, frame_count);
  run.results = results.load();
  run.wrong_results = wrong.load();
  const StreamingTracker::Stats& stats = run.camera.stats;
  std::cout << "240 fps camera, " << frame_count << " frames: push->result p50 "
            << stats.latency_p50_ms << " ms, p99 " << stats.latency_p99_ms << " ms, max "
            << stats.latency_max_ms << " ms (budget p99 <= 4.17 ms); dropped " << stats.dropped
            << ", camera pushes late by > 1 period " << run.camera.late_pushes << "\n";
  return run;
}

}  // namespace sphere::testing
