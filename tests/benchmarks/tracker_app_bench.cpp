// sphere_tracker end to end (issue 7): frames per second of the whole job (decode thread ->
// queue -> engine -> CSV) against decoding alone, measured in the same process on the same
// clip, as medians over repetitions, and the ratio of the two. Budget (design.md): >= 480 fps
// with 6 markers on 848x480 H.264, and >= 70 % of the decode-only throughput.
//
//   tracker_app_bench [CLIP.mp4 GT.csv]   (default: the sample in data/)
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/tracker_app.hpp"
#include "sphere/video_source.hpp"

namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// s, CPU time of every thread of this process so far (user + system). Why beside the fps: on
// the shared 2-core machine other jobs move wall-clock throughput by +-20 % between runs, while
// the CPU a run spends moves only by what they do to the caches.
double ProcessCpuS() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  const auto seconds = [](const timeval& t) { return t.tv_sec + 1e-6 * t.tv_usec; };
  return seconds(usage.ru_utime) + seconds(usage.ru_stime);
}

double DecodeOnlyFps(const std::string& clip) {
  const auto start = std::chrono::steady_clock::now();
  auto source = sphere::VideoSource::Open(clip);
  cv::Mat frame;
  std::int64_t index = 0, frames = 0;
  double t = 0;
  std::string message;
  while (source->Read(&frame, &index, &t, &message) != sphere::VideoSource::ReadStatus::kEnd) {
    ++frames;
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return frames / s;
}

double TrackerFps(const std::string& clip, const std::string& gt, std::int64_t* frames) {
  sphere::TrackerAppOptions o;
  o.input = clip;
  o.init_file = gt;
  o.out_csv = "/tmp/sphere_tracker_app_bench.csv";
  o.quiet = true;
  const auto start = std::chrono::steady_clock::now();
  if (sphere::RunTrackerApp(o) != sphere::kExitOk) return 0.0;
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  auto source = sphere::VideoSource::Open(clip);
  *frames = source->FrameCountHint();
  std::remove(o.out_csv.c_str());
  return *frames / s;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string clip = argc > 2 ? argv[1] : SPHERE_SOURCE_DIR "/data/athlete_sample.mp4";
  const std::string gt = argc > 2 ? argv[2] : SPHERE_SOURCE_DIR "/data/athlete_sample_gt.csv";
  constexpr int kRepetitions = 5;
  constexpr double kMinFps = 480.0;
  constexpr double kMinShareOfDecode = 0.70;
  std::vector<double> decode, tracker, decode_cpu_s, tracker_cpu_s;
  std::int64_t frames = 0;
  for (int i = 0; i < kRepetitions; ++i) {
    double cpu_start_s = ProcessCpuS();
    decode.push_back(DecodeOnlyFps(clip));
    decode_cpu_s.push_back(ProcessCpuS() - cpu_start_s);
    cpu_start_s = ProcessCpuS();
    tracker.push_back(TrackerFps(clip, gt, &frames));
    tracker_cpu_s.push_back(ProcessCpuS() - cpu_start_s);
  }
  const double d = Median(decode), t = Median(tracker);
  std::printf("clip %s, %lld frames, %d repetitions (medians)\n", clip.c_str(),
              static_cast<long long>(frames), kRepetitions);
  std::printf("decode only      %8.1f fps\n", d);
  std::printf("sphere_tracker   %8.1f fps   budget >= %.0f fps: %s\n", t, kMinFps,
              t >= kMinFps ? "met" : "NOT met");
  std::printf("ratio            %8.2f       budget >= %.2f: %s\n", t / d, kMinShareOfDecode,
              t / d >= kMinShareOfDecode ? "met" : "NOT met");
  // The least disturbed repetition of each, and the CPU per frame: what a loaded machine does
  // to the medians shows here as a gap between best and median, not in the CPU.
  const double best_d = *std::max_element(decode.begin(), decode.end());
  const double best_t = *std::max_element(tracker.begin(), tracker.end());
  std::printf("best of %d       %8.1f / %.1f fps, ratio %.2f\n", kRepetitions, best_t, best_d,
              best_t / best_d);
  if (frames > 0) {
    const double per_frame_ms = 1e3 / static_cast<double>(frames);
    const double tracker_cpu_ms = Median(tracker_cpu_s) * per_frame_ms;
    std::printf("CPU per frame    decode only %.3f ms, sphere_tracker %.3f ms (all threads)\n",
                Median(decode_cpu_s) * per_frame_ms, tracker_cpu_ms);
    // However well decoding and tracking overlap, the job cannot take less wall time than its
    // CPU time spread over every core, so the ratio cannot exceed cores x (decode-alone wall
    // time per frame) / (sphere_tracker CPU per frame). A ceiling below the budget says the
    // budget needs less CPU per frame (decode + track), which no balance between the threads
    // gives. Meaningful on an otherwise idle machine only: other jobs stretch the decode-alone
    // wall time, not the CPU, and push the ceiling up.
    const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
    const double ceiling = cores * (1e3 / d) / tracker_cpu_ms;
    std::printf(
        "ratio ceiling    %8.2f       (%u cores x %.3f ms decode-alone wall / %.3f ms CPU; "
        "idle machine only)\n",
        ceiling, cores, 1e3 / d, tracker_cpu_ms);
  }
  return 0;
}
