#include "sphere/video_source.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

namespace sphere {

namespace fs = std::filesystem;

namespace {

constexpr double kMaxFps = 100000.0;

// Cameras on Linux are V4L2 devices; asking for it directly spares probing every other backend
// (GStreamer, USB depth cameras...) when the device is missing.
#ifdef __linux__
constexpr int kCameraBackend = cv::CAP_V4L2;
#else
constexpr int kCameraBackend = cv::CAP_ANY;
#endif

// A timestamp this many frame periods past the expected one means the decoder skipped frames.
constexpr double kSkippedFramePeriods = 1.5;

std::string SizeText(cv::Size size) {
  return std::to_string(size.width) + "x" + std::to_string(size.height);
}

std::string FpsText(double fps) {
  std::ostringstream text;
  text << fps;
  return text.str();
}

bool IsCameraIndex(const std::string& spec) {
  return !spec.empty() && spec.size() <= 4 &&
         std::all_of(spec.begin(), spec.end(), [](unsigned char c) { return std::isdigit(c); });
}

// The first bytes of a file, printable, so that "not a video" shows what the file is instead.
std::string FirstBytesText(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  char bytes[16] = {};
  file.read(bytes, sizeof(bytes));
  std::string text;
  for (std::streamsize i = 0; i < file.gcount(); ++i) {
    const auto c = static_cast<unsigned char>(bytes[i]);
    text += std::isprint(c) ? static_cast<char>(c) : '.';
  }
  return text;
}

double ValidFpsOr(double fps, double fallback_fps) {
  return std::isfinite(fps) && fps > 0.0 && fps <= kMaxFps ? fps : fallback_fps;
}

// ---------------------------------------------------------------------------------------------
// Video files and cameras, through cv::VideoCapture.
// ---------------------------------------------------------------------------------------------
class CaptureSource final : public VideoSource {
 public:
  // A file: every check that can name the problem comes before OpenCV, whose own failure says
  // only "could not open".
  static std::unique_ptr<CaptureSource> OpenFile(const std::string& path, const Options& options) {
    std::error_code error;
    const fs::file_status status = fs::status(path, error);
    if (!fs::exists(status)) {
      std::string hint = "check the path";
      if (path.find('*') != std::string::npos || path.find('?') != std::string::npos) {
        hint =
            "wildcards are not expanded; for an image sequence give a printf pattern such as "
            "'frames/%06d.jpg'";
      } else if (fs::path(path).is_relative()) {
        hint += " (relative to the current folder '" + fs::current_path(error).string() + "')";
      }
      throw std::runtime_error("input '" + path + "' does not exist: " + hint + ".");
    }
    if (fs::is_directory(status)) {
      throw std::runtime_error("input '" + path +
                               "' is a folder, not a video: for an image sequence give a printf "
                               "pattern such as '" +
                               (fs::path(path) / "%06d.jpg").string() + "'.");
    }
    {
      std::FILE* file = std::fopen(path.c_str(), "rb");
      if (file == nullptr) {
        const int open_errno = errno;
        throw std::runtime_error("input '" + path + "' cannot be read (" +
                                 std::generic_category().message(open_errno) +
                                 "): check its permissions and that this user may read it.");
      }
      char byte = 0;
      const std::size_t got = std::fread(&byte, 1, 1, file);
      const bool read_failed = std::ferror(file) != 0;
      const int read_errno = errno;
      std::fclose(file);
      if (read_failed) {
        throw std::runtime_error("input '" + path + "' cannot be read (" +
                                 std::generic_category().message(read_errno) +
                                 "): the file or its disk may be damaged.");
      }
      if (got == 0) {
        throw std::runtime_error("input '" + path +
                                 "' is empty (0 bytes), so it holds no video: the recording or "
                                 "the copy probably failed; record or copy it again.");
      }
    }
    const auto size_bytes = fs::file_size(path, error);

    auto source = std::unique_ptr<CaptureSource>(new CaptureSource(options));
    source->is_file_ = true;
    source->name_ = path;
    // FFmpeg only: it reads every format worth recording in, gives the timestamps and frame
    // counts that damage detection relies on, and fails fast. The other backends CAP_ANY would
    // try (GStreamer, ...) take seconds to refuse a bad file and leak while doing so.
    if (!source->capture_.open(path, cv::CAP_FFMPEG)) {
      throw std::runtime_error(
          "input '" + path + "' (" + std::to_string(size_bytes) +
          " bytes) is not a video OpenCV can open: it is not a video at all (it starts with \"" +
          FirstBytesText(path) +
          "\"), or it is damaged, e.g. an MP4 whose recording was cut off before its index (moov) "
          "was written; check the file with ffprobe, recover it with a tool such as untrunc, "
          "or record it again.");
    }
    const double count = source->capture_.get(cv::CAP_PROP_FRAME_COUNT);
    source->frame_count_hint_ =
        std::isfinite(count) && count > 0 ? static_cast<std::int64_t>(std::llround(count)) : -1;
    source->fps_ = ValidFpsOr(source->capture_.get(cv::CAP_PROP_FPS), options.fallback_fps);
    if (!source->ReadFirstFrame()) {
      throw std::runtime_error(
          "input '" + path + "' is a video container but holds no decodable frame" +
          (source->frame_count_hint_ > 0
               ? " (its header announces " + std::to_string(source->frame_count_hint_) + ")"
               : std::string()) +
          ": it is a zero-length recording or damaged from its first frame; record it again.");
    }
    source->description_ =
        "video '" + path + "' (" + SizeText(source->frame_size_) + ", " + FpsText(source->fps_) +
        " fps, " +
        (source->frame_count_hint_ > 0 ? std::to_string(source->frame_count_hint_) + " frames"
                                       : std::string("frame count unknown")) +
        ", " + source->capture_.getBackendName() + ")";
    return source;
  }

  static std::unique_ptr<CaptureSource> OpenCamera(int index, const Options& options) {
    auto source = std::unique_ptr<CaptureSource>(new CaptureSource(options));
    source->name_ = "camera " + std::to_string(index);
    if (!source->capture_.open(index, kCameraBackend)) {
      throw std::runtime_error("camera " + std::to_string(index) +
                               " could not be opened: check that it is connected, that no other "
                               "program uses it, and that this user may access it (on Linux "
                               "/dev/video" +
                               std::to_string(index) + "); to read a file named '" +
                               std::to_string(index) + "' give it as './" + std::to_string(index) +
                               "'.");
    }
    source->fps_ = ValidFpsOr(source->capture_.get(cv::CAP_PROP_FPS), options.fallback_fps);
    source->frame_count_hint_ = -1;
    if (!source->ReadFirstFrame()) {
      throw std::runtime_error("camera " + std::to_string(index) +
                               " opened but delivered no frame: check that it is not in use "
                               "and that its mode is supported.");
    }
    source->description_ = "camera " + std::to_string(index) + " (" +
                           SizeText(source->frame_size_) + ", " + FpsText(source->fps_) + " fps, " +
                           source->capture_.getBackendName() + ")";
    return source;
  }

  ReadStatus Read(cv::Mat* frame, std::int64_t* frame_index, double* time_s,
                  std::string* message) override {
    message->clear();
    if (!has_pending_) {
      if (ended_) return ReadStatus::kEnd;
      if (!ReadNext(&pending_)) {
        ended_ = true;
        if (is_file_ && frame_count_hint_ > 0 && next_index_ < frame_count_hint_) {
          *frame_index = next_index_;
          *time_s = static_cast<double>(next_index_) / fps_;
          // Containers without per-frame timestamps (AVI) renumber the frames after a damaged
          // stretch, so the shortfall is only certain here, at the end.
          *message = "'" + name_ + "': decoding stopped at frame " + std::to_string(next_index_) +
                     " but the file announces " + std::to_string(frame_count_hint_) +
                     " frames: " + std::to_string(frame_count_hint_ - next_index_) +
                     " frames are missing because the file is truncated or damaged from frame " +
                     std::to_string(next_index_) +
                     " on (or earlier, if its container does not time-stamp frames).";
          return ReadStatus::kDamaged;
        }
        if (!is_file_) {
          *message = name_ + " stopped delivering frames after frame " +
                     std::to_string(next_index_ - 1) + ".";
        }
        return ReadStatus::kEnd;
      }
      has_pending_ = true;
      pending_index_ = next_index_;
      pending_time_s_ = PendingTime();
      if (pending_index_ > next_index_) {
        // The decoder skipped undecodable frames: report them, then deliver this one.
        *frame_index = next_index_;
        *time_s = static_cast<double>(next_index_) / fps_;
        *message = "'" + name_ + "': frames " + std::to_string(next_index_) + ".." +
                   std::to_string(pending_index_ - 1) +
                   " could not be decoded (damaged); reading continues with frame " +
                   std::to_string(pending_index_) + ".";
        next_index_ = pending_index_;
        return ReadStatus::kDamaged;
      }
    }
    has_pending_ = false;
    cv::swap(*frame, pending_);
    *frame_index = pending_index_;
    *time_s = pending_time_s_;
    next_index_ = pending_index_ + 1;
    if (frame->size() != frame_size_) {
      *message = "'" + name_ + "': frame " + std::to_string(pending_index_) + " is " +
                 SizeText(frame->size()) + " but the frames before it are " +
                 SizeText(frame_size_) + ".";
      frame_size_ = frame->size();
      return ReadStatus::kSizeChanged;
    }
    return ReadStatus::kFrame;
  }

 private:
  explicit CaptureSource(const Options& options) : options_(options) {}

  bool ReadFirstFrame() {
    if (!ReadNext(&pending_) || pending_.empty()) return false;
    has_pending_ = true;
    pending_index_ = 0;
    first_time_ms_ = last_time_ms_;
    pending_time_s_ = PendingTime();
    frame_size_ = pending_.size();
    started_at_ = std::chrono::steady_clock::now();
    return true;
  }

  // Decodes the next frame into *frame and reads its container timestamp.
  bool ReadNext(cv::Mat* frame) {
    if (!capture_.read(*frame) || frame->empty()) return false;
    const double time_ms = capture_.get(cv::CAP_PROP_POS_MSEC);
    time_valid_ =
        std::isfinite(time_ms) && time_ms >= 0.0 && (!has_time_ || time_ms > last_time_ms_);
    if (time_valid_) {
      last_time_ms_ = time_ms;
      has_time_ = true;
    }
    return true;
  }

  // Timestamp of pending_, and for files the index its timestamp implies (pending_index_).
  double PendingTime() {
    if (!is_file_) {
      // Camera timestamps differ by driver (boot time, epoch, none): time since the first frame
      // from a monotonic clock is the one meaning they share.
      if (pending_index_ == 0) return 0.0;
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - started_at_).count();
    }
    if (!time_valid_) return static_cast<double>(pending_index_) / fps_;
    const double elapsed_s = (last_time_ms_ - first_time_ms_) / 1000.0;
    const double expected_s = static_cast<double>(next_index_) / fps_;
    if (elapsed_s > expected_s + kSkippedFramePeriods / fps_) {
      pending_index_ = static_cast<std::int64_t>(std::llround(elapsed_s * fps_));
    }
    return last_time_ms_ / 1000.0;
  }

  Options options_;
  cv::VideoCapture capture_;
  std::string name_;
  bool is_file_ = false;
  bool ended_ = false;

  cv::Mat pending_;  // decoded, not yet delivered
  bool has_pending_ = false;
  std::int64_t pending_index_ = 0;
  double pending_time_s_ = 0;
  std::int64_t next_index_ = 0;  // index the next delivered frame should have

  bool time_valid_ = false;  // the last decoded frame had a usable container timestamp
  bool has_time_ = false;
  double last_time_ms_ = 0;
  double first_time_ms_ = 0;
  std::chrono::steady_clock::time_point started_at_;
};

// ---------------------------------------------------------------------------------------------
// Image sequences: our own reader rather than OpenCV's CAP_IMAGES, which stops at the first
// missing file and converts every image to 8-bit BGR.
// ---------------------------------------------------------------------------------------------
class SequenceSource final : public VideoSource {
 public:
  static std::unique_ptr<SequenceSource> Open(const std::string& pattern, const Options& options) {
    auto source = std::unique_ptr<SequenceSource>(new SequenceSource());
    source->pattern_ = pattern;
    source->ParsePattern();
    source->ListFiles();
    source->fps_ = options.fallback_fps;
    source->frame_count_hint_ = source->last_number_ - source->first_number_ + 1;
    const std::string first_path = source->PathOf(source->first_number_);
    if (!source->Decode(first_path, &source->pending_)) {
      throw std::runtime_error("the first image of sequence '" + pattern + "', '" + first_path +
                               "', cannot be decoded: it is damaged or not an image; remove it "
                               "or fix it.");
    }
    source->has_pending_ = true;
    source->frame_size_ = source->pending_.size();
    source->description_ = "image sequence '" + pattern + "' (" + SizeText(source->frame_size_) +
                           ", " + FpsText(source->fps_) + " fps assumed, " +
                           std::to_string(source->frame_count_hint_) + " frames, files " +
                           std::to_string(source->first_number_) + ".." +
                           std::to_string(source->last_number_) + ")";
    return source;
  }

  ReadStatus Read(cv::Mat* frame, std::int64_t* frame_index, double* time_s,
                  std::string* message) override {
    message->clear();
    if (next_number_ > last_number_) return ReadStatus::kEnd;
    const std::int64_t index = next_number_ - first_number_;
    *frame_index = index;
    *time_s = static_cast<double>(index) / fps_;
    if (!std::binary_search(numbers_.begin(), numbers_.end(), next_number_)) {
      const auto next_present = std::upper_bound(numbers_.begin(), numbers_.end(), next_number_);
      const std::int64_t resume = *next_present;  // the last number is present, so one follows
      const std::int64_t missing_last = resume - 1;
      if (missing_last == next_number_) {
        *message = "image '" + PathOf(next_number_) + "' (frame " + std::to_string(index) +
                   ") is missing from sequence '" + pattern_ + "'";
      } else {
        *message = "images '" + PathOf(next_number_) + "'..'" + PathOf(missing_last) +
                   "' (frames " + std::to_string(index) + ".." +
                   std::to_string(missing_last - first_number_) + ") are missing from sequence '" +
                   pattern_ + "'";
      }
      *message += "; reading continues with frame " + std::to_string(resume - first_number_) + ".";
      next_number_ = resume;
      return ReadStatus::kGap;
    }
    const std::string path = PathOf(next_number_);
    ++next_number_;
    if (has_pending_) {
      has_pending_ = false;
      cv::swap(*frame, pending_);
    } else if (!Decode(path, frame)) {
      *message = "image '" + path + "' (frame " + std::to_string(index) +
                 ") cannot be decoded: it is damaged or not an image; reading continues.";
      return ReadStatus::kDamaged;
    }
    if (frame->size() != frame_size_) {
      *message = "image '" + path + "' (frame " + std::to_string(index) + ") is " +
                 SizeText(frame->size()) + " but the frames before it are " +
                 SizeText(frame_size_) + ".";
      frame_size_ = frame->size();
      return ReadStatus::kSizeChanged;
    }
    return ReadStatus::kFrame;
  }

 private:
  SequenceSource() = default;

  // Splits "dir/name%06d.png" into folder, prefix, conversion and suffix.
  void ParsePattern() {
    const fs::path pattern_path(pattern_);
    const std::string file_name = pattern_path.filename().string();
    folder_ = pattern_path.has_parent_path() ? pattern_path.parent_path() : fs::path(".");
    const auto bad_pattern = [this](const std::string& why) {
      return std::runtime_error("image-sequence pattern '" + pattern_ + "' " + why +
                                "; write it like 'frames/%06d.jpg' (one integer conversion in "
                                "the file name).");
    };
    if (folder_.string().find('%') != std::string::npos) {
      throw bad_pattern("has a '%' in its folder part");
    }
    const std::size_t percent = file_name.find('%');
    std::size_t end = percent + 1;
    while (end < file_name.size() && (std::isdigit(static_cast<unsigned char>(file_name[end])))) {
      ++end;
    }
    if (end >= file_name.size() ||
        (file_name[end] != 'd' && file_name[end] != 'i' && file_name[end] != 'u')) {
      throw bad_pattern("has no integer conversion such as %06d or %d after its '%'");
    }
    conversion_ = "%" + file_name.substr(percent + 1, end - percent - 1) + "lld";
    prefix_ = file_name.substr(0, percent);
    suffix_ = file_name.substr(end + 1);
    if (suffix_.find('%') != std::string::npos) {
      throw bad_pattern("has more than one '%'");
    }
  }

  void ListFiles() {
    std::error_code error;
    if (!fs::is_directory(folder_, error)) {
      throw std::runtime_error("the folder '" + folder_.string() + "' of image-sequence pattern '" +
                               pattern_ + "' does not exist: check the path.");
    }
    fs::directory_iterator entries(folder_, error);
    if (error) {
      throw std::runtime_error("the folder '" + folder_.string() + "' of image-sequence pattern '" +
                               pattern_ + "' cannot be listed (" + error.message() +
                               "): check its permissions.");
    }
    for (const fs::directory_entry& entry : entries) {
      const std::string name = entry.path().filename().string();
      if (name.size() <= prefix_.size() + suffix_.size()) continue;
      if (name.compare(0, prefix_.size(), prefix_) != 0) continue;
      if (name.compare(name.size() - suffix_.size(), suffix_.size(), suffix_) != 0) continue;
      const std::string digits =
          name.substr(prefix_.size(), name.size() - prefix_.size() - suffix_.size());
      if (digits.size() > 12 || !std::all_of(digits.begin(), digits.end(),
                                             [](unsigned char c) { return std::isdigit(c); })) {
        continue;
      }
      const std::int64_t number = std::stoll(digits);
      // Only names the pattern itself would print: "%06d" matches 000012, not 12 or 0000012.
      if (FormatNumber(number) != digits) continue;
      numbers_.push_back(number);
    }
    if (numbers_.empty()) {
      throw std::runtime_error("image-sequence pattern '" + pattern_ + "' matches no file in '" +
                               folder_.string() + "' (looked for names like '" + prefix_ +
                               FormatNumber(0) + suffix_ +
                               "'): check the folder, the extension and the digit count.");
    }
    std::sort(numbers_.begin(), numbers_.end());
    first_number_ = numbers_.front();
    last_number_ = numbers_.back();
    next_number_ = first_number_;
  }

  std::string FormatNumber(std::int64_t number) const {
    char text[64];
    std::snprintf(text, sizeof(text), conversion_.c_str(), static_cast<long long>(number));
    return text;
  }

  std::string PathOf(std::int64_t number) const {
    return (folder_ / (prefix_ + FormatNumber(number) + suffix_)).string();
  }

  // Reads through a reused byte buffer, so that "cannot be read" and "cannot be decoded" differ
  // and the file buffer is not reallocated per frame.
  bool Decode(const std::string& path, cv::Mat* frame) {
    std::ifstream file(path, std::ios::binary | std::ios::ate);
    if (!file) return false;
    const std::streamsize size = file.tellg();
    if (size <= 0) return false;
    file.seekg(0);
    bytes_.resize(static_cast<std::size_t>(size));
    if (!file.read(reinterpret_cast<char*>(bytes_.data()), size)) return false;
    cv::imdecode(bytes_, cv::IMREAD_UNCHANGED, frame);
    return !frame->empty();
  }

  std::string pattern_;
  fs::path folder_;
  std::string prefix_, conversion_, suffix_;
  std::vector<std::int64_t> numbers_;  // sorted file numbers present
  std::int64_t first_number_ = 0, last_number_ = 0, next_number_ = 0;
  std::vector<unsigned char> bytes_;
  cv::Mat pending_;  // the first image, decoded by Open()
  bool has_pending_ = false;
};

}  // namespace

void VideoSource::Options::Validate() const {
  if (!(fallback_fps > 0.0 && fallback_fps <= kMaxFps)) {
    throw std::invalid_argument("VideoSource::Options::fallback_fps is " + FpsText(fallback_fps) +
                                "; it must be in (0, 100000]");
  }
}

std::unique_ptr<VideoSource> VideoSource::Open(const std::string& spec) {
  return Open(spec, Options());
}

std::unique_ptr<VideoSource> VideoSource::Open(const std::string& spec, const Options& options) {
  options.Validate();
  if (spec.empty()) {
    throw std::runtime_error(
        "no input given: pass a video file, an image-sequence pattern such as "
        "'frames/%06d.jpg', or a camera index such as 0.");
  }
  std::error_code error;
  const bool exists = fs::exists(spec, error);
  if (!exists && IsCameraIndex(spec)) return CaptureSource::OpenCamera(std::stoi(spec), options);
  if (!exists && fs::path(spec).filename().string().find('%') != std::string::npos) {
    return SequenceSource::Open(spec, options);
  }
  return CaptureSource::OpenFile(spec, options);
}

const char* ToString(VideoSource::ReadStatus status) {
  switch (status) {
    case VideoSource::ReadStatus::kFrame:
      return "frame";
    case VideoSource::ReadStatus::kEnd:
      return "end";
    case VideoSource::ReadStatus::kDamaged:
      return "damaged";
    case VideoSource::ReadStatus::kGap:
      return "gap";
    case VideoSource::ReadStatus::kSizeChanged:
      return "size_changed";
  }
  return "end";
}

std::optional<VideoSource::ReadStatus> ReadStatusFromString(std::string_view text) {
  for (auto status : {VideoSource::ReadStatus::kFrame, VideoSource::ReadStatus::kEnd,
                      VideoSource::ReadStatus::kDamaged, VideoSource::ReadStatus::kGap,
                      VideoSource::ReadStatus::kSizeChanged}) {
    if (text == ToString(status)) return status;
  }
  return std::nullopt;
}

}  // namespace sphere
