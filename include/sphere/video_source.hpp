// Where frames come from: a video file, an image sequence or a camera, with every way an input
// can be bad turned into a clear message. This is what sphere_tracker reads.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include <opencv2/core.hpp>

namespace sphere {

class VideoSource {
 public:
  struct Options {
    // fps, frame rate for inputs that carry none (image sequences, containers without a valid
    // rate); timestamps are then frame_index / fallback_fps. (0, 100000].
    double fallback_fps = 240.0;

    // Throws std::invalid_argument naming the field, its value and the rule.
    void Validate() const;
  };

  // spec: a video file, an image-sequence pattern (printf style, e.g. "frames/%06d.jpg", frames
  // numbered from the first file that exists, which is frame 0), or a camera index ("0").
  // Throws std::runtime_error with a message saying what is wrong, where, and what to do
  // (missing file, unreadable, not a video, zero frames, pattern matching nothing), and
  // std::invalid_argument on bad options.
  static std::unique_ptr<VideoSource> Open(const std::string& spec);
  static std::unique_ptr<VideoSource> Open(const std::string& spec, const Options& options);

  virtual ~VideoSource() = default;
  VideoSource(const VideoSource&) = delete;
  VideoSource& operator=(const VideoSource&) = delete;

  enum class ReadStatus {
    kFrame,        // *frame holds the next frame
    kEnd,          // no more frames
    kDamaged,      // undecodable frame(s) at *frame_index; *frame is untouched
    kGap,          // image(s) missing from a sequence at *frame_index; *frame is untouched
    kSizeChanged,  // *frame holds the next frame, whose size differs from the previous one
  };

  // Reads the next frame, as stored: gray, BGR or BGRA, 8 or 16 bit (the engine converts).
  // *frame_index is the frame's index in the input; *time_s its timestamp in s (from the
  // container when valid, else index / fps). On kDamaged, kGap and kSizeChanged, *message says
  // what and where (frame index); the caller may keep reading. *message is cleared otherwise.
  // *frame keeps its buffer when the size does not change. Every pointer must be non-null.
  // One thread at a time.
  virtual ReadStatus Read(cv::Mat* frame, std::int64_t* frame_index, double* time_s,
                          std::string* message) = 0;

  // fps of the input, or Options::fallback_fps when it has none.
  double Fps() const { return fps_; }
  // Size of the most recent frame (of the first one right after Open()).
  cv::Size FrameSize() const { return frame_size_; }
  // Frames the input announces, -1 when unknown (cameras). Damaged inputs deliver fewer.
  std::int64_t FrameCountHint() const { return frame_count_hint_; }
  // One line for logs, e.g. "video 'run1.mp4' (848x480, 240 fps, 14400 frames)".
  const std::string& Description() const { return description_; }

 protected:
  VideoSource() = default;

  double fps_ = 0;
  cv::Size frame_size_;
  std::int64_t frame_count_hint_ = -1;
  std::string description_;
};

// "frame", "end", "damaged", "gap", "size_changed".
const char* ToString(VideoSource::ReadStatus status);
// Inverse of ToString; std::nullopt for any other spelling.
std::optional<VideoSource::ReadStatus> ReadStatusFromString(std::string_view text);

}  // namespace sphere
