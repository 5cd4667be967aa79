// Writing synthetic clips to disk and round-tripping frames through real codecs.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "sphere/synthetic_scene.hpp"

namespace sphere::synth {
namespace {

std::string Lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

// Debian's OpenCV 4.6 FFmpeg backend writes H.264 with libx264 under the 'avc1' tag in .mp4,
// and FFV1 (lossless) in .mkv / .avi.
int FourccFor(Codec codec) {
  return codec == Codec::kH264 ? cv::VideoWriter::fourcc('a', 'v', 'c', '1')
                               : cv::VideoWriter::fourcc('F', 'F', 'V', '1');
}

std::optional<Codec> CodecForPath(const std::string& path) {
  const std::string ext = Lowercase(std::filesystem::path(path).extension().string());
  if (ext == ".mp4") return Codec::kH264;
  if (ext == ".mkv" || ext == ".avi") return Codec::kLossless;
  return std::nullopt;
}

void OpenWriter(const std::string& path, Codec codec, double fps, cv::Size size,
                cv::VideoWriter* writer) {
  if (!writer->open(path, cv::CAP_FFMPEG, FourccFor(codec), fps, size, true)) {
    throw std::runtime_error("cannot open video writer for " + path + " (" + ToString(codec) +
                             " through OpenCV's FFmpeg backend)");
  }
}

}  // namespace

void WriteClip(const SceneRenderer& renderer, const std::string& video_path,
               const std::string& ground_truth_csv_path) {
  const std::optional<Codec> codec = CodecForPath(video_path);
  if (!codec) {
    throw std::runtime_error("cannot write " + video_path +
                             ": the extension must be .mp4 (H.264) or .mkv/.avi (lossless FFV1)");
  }
  std::ofstream csv(ground_truth_csv_path);
  if (!csv) throw std::runtime_error("cannot write ground truth " + ground_truth_csv_path);
  cv::VideoWriter writer;
  OpenWriter(video_path, *codec, renderer.Fps(), renderer.FrameSize(), &writer);
  csv << "frame,id,cx,cy,r,visible\n" << std::fixed;
  cv::Mat frame;
  std::vector<GroundTruthRow> truth;
  for (int i = 0; i < renderer.FrameCount(); ++i) {
    renderer.Render(i, &frame, &truth);
    writer.write(frame);
    // Render reports markers in draw order; files are easier to read by id.
    std::sort(truth.begin(), truth.end(),
              [](const GroundTruthRow& a, const GroundTruthRow& b) { return a.id < b.id; });
    for (const GroundTruthRow& row : truth) {
      csv << row.frame << ',' << row.id << ',' << std::setprecision(6) << row.circle.cx << ','
          << row.circle.cy << ',' << row.circle.r << ',' << std::setprecision(4) << row.visible
          << '\n';
    }
  }
  writer.release();
  csv.flush();
  if (!csv) throw std::runtime_error("error while writing ground truth " + ground_truth_csv_path);
  std::error_code error;
  if (std::filesystem::file_size(video_path, error) == 0 || error) {
    throw std::runtime_error("video " + video_path + " is empty after writing");
  }
}

void RoundTripThroughCodec(const std::vector<cv::Mat>& frames, double fps, Codec codec,
                           std::vector<cv::Mat>* decoded) {
  decoded->clear();
  if (frames.empty()) return;
  static std::atomic<unsigned> counter{0};
  const auto stamp = std::chrono::steady_clock::now().time_since_epoch().count();
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() /
      ("sphere_roundtrip_" + std::to_string(stamp) + "_" + std::to_string(counter++) +
       (codec == Codec::kH264 ? ".mp4" : ".mkv"));
  struct Remover {
    std::filesystem::path path;
    ~Remover() {
      std::error_code ignored;
      std::filesystem::remove(path, ignored);
    }
  } remover{path};
  cv::VideoWriter writer;
  OpenWriter(path.string(), codec, fps, frames.front().size(), &writer);
  cv::Mat bgr;
  for (const cv::Mat& frame : frames) {
    if (frame.size() != frames.front().size()) {
      throw std::runtime_error("RoundTripThroughCodec: frames differ in size (" + path.string() +
                               ")");
    }
    if (frame.channels() == 1) {
      cv::cvtColor(frame, bgr, cv::COLOR_GRAY2BGR);
      writer.write(bgr);
    } else {
      writer.write(frame);
    }
  }
  writer.release();
  cv::VideoCapture capture(path.string(), cv::CAP_FFMPEG);
  if (!capture.isOpened()) throw std::runtime_error("cannot read back " + path.string());
  cv::Mat frame;
  while (capture.read(frame)) decoded->push_back(frame.clone());
}

}  // namespace sphere::synth
