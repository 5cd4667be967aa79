// sphere_tracker end to end (issue 7): frames per second of the whole job (decode thread ->
// queue -> engine -> CSV) against decoding alone, measured in the same process on the same
// clip, as medians over repetitions, and the ratio of the two. Budget (design.md): >= 480 fps
// with 6 markers on 848x480 H.264, and >= 70 % of the decode-only throughput.
//
//   tracker_app_bench [CLIP.mp4 GT.csv]   (default: the sample in data/)
//
// Beside the clip's ratio it prints, measured the same way:
//  - the ratio on a long recording: the athlete preset rendered for kLongFrames frames (10 s,
//    what `sphere_synth --preset athlete --frames 2400` writes), cached next to this binary.
//    Why: a lab's recordings are minutes long, the sample 2 s, and a run's fixed start-up
//    cost weighs on the sample's ratio five times as much as on 10 s;
//  - that start-up cost and the ratio without it: a line fitted through the times of the
//    clip's first kShortFrames frames and of the whole clip (the tool and decoding alone,
//    each cut at the same frame), whose intercept is the fixed cost of a run and whose slopes'
//    quotient the steady-state ratio.
#include <sys/resource.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/tracker_app.hpp"
#include "sphere/video_source.hpp"

namespace {

constexpr int kLongFrames = 2400;       // 10 s at 240 fps
constexpr std::uint64_t kLongSeed = 1;  // sphere_synth's default seed
constexpr int kRepetitions = 5;         // the clip's
constexpr int kLongRepetitions = 3;     // ~5 s each: the bench stays well under 2 min
constexpr std::array<std::int64_t, 2> kShortFrames = {24, 120};  // the fit's cut points
constexpr double kMinFps = 480.0;
constexpr double kMinShareOfDecode = 0.70;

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

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Wall time of decoding the clip's first `max_frames` frames (-1: all), its opening included;
// *frames: how many there were.
double DecodeOnlyS(const std::string& clip, std::int64_t max_frames, std::int64_t* frames) {
  const auto start = std::chrono::steady_clock::now();
  auto source = sphere::VideoSource::Open(clip);
  cv::Mat frame;
  std::int64_t index = 0;
  double t = 0;
  std::string message;
  *frames = 0;
  while ((max_frames < 0 || *frames < max_frames) &&
         source->Read(&frame, &index, &t, &message) != sphere::VideoSource::ReadStatus::kEnd) {
    ++*frames;
  }
  return SecondsSince(start);
}

// Wall time of the whole tool on the clip's first `max_frames` frames (-1: all); 0 when it
// failed. *frames: how many it tracked.
double TrackerS(const std::string& clip, const std::string& gt, std::int64_t max_frames,
                std::int64_t* frames) {
  sphere::TrackerAppOptions o;
  o.input = clip;
  o.init_file = gt;
  o.out_csv = "/tmp/sphere_tracker_app_bench.csv";
  o.quiet = true;
  o.max_frames = max_frames;
  const auto start = std::chrono::steady_clock::now();
  if (sphere::RunTrackerApp(o) != sphere::kExitOk) return 0.0;
  const double s = SecondsSince(start);
  const std::int64_t count = sphere::VideoSource::Open(clip)->FrameCountHint();
  *frames = max_frames < 0 ? count : std::min(count, max_frames);
  std::remove(o.out_csv.c_str());
  return s;
}

// Medians over interleaved repetitions (decode alone, then the tool, so both see the same
// machine) of one clip cut at max_frames.
struct Timing {
  std::int64_t frames = 0;
  double decode_s = 0, tracker_s = 0;            // medians of the wall times
  double best_decode_s = 0, best_tracker_s = 0;  // the least disturbed repetitions
  double decode_cpu_s = 0, tracker_cpu_s = 0;    // medians of the CPU times (all threads)
  double DecodeFps() const { return frames / decode_s; }
  double TrackerFps() const { return tracker_s > 0 ? frames / tracker_s : 0.0; }
  double Ratio() const { return TrackerFps() / DecodeFps(); }
};

// One Timing per cut of `max_frames` (-1: the whole clip). The cuts are interleaved within each
// repetition, so a change of the machine's load moves all of them alike rather than the fit's
// slope.
std::vector<Timing> Measure(const std::string& clip, const std::string& gt,
                            const std::vector<std::int64_t>& max_frames, int repetitions) {
  const std::size_t cuts = max_frames.size();
  std::vector<std::vector<double>> decode(cuts), tracker(cuts), decode_cpu(cuts), tracker_cpu(cuts);
  std::vector<Timing> timings(cuts);
  for (int i = 0; i < repetitions; ++i) {
    for (std::size_t c = 0; c < cuts; ++c) {
      double cpu_start_s = ProcessCpuS();
      std::int64_t decoded = 0;
      decode[c].push_back(DecodeOnlyS(clip, max_frames[c], &decoded));
      decode_cpu[c].push_back(ProcessCpuS() - cpu_start_s);
      cpu_start_s = ProcessCpuS();
      tracker[c].push_back(TrackerS(clip, gt, max_frames[c], &timings[c].frames));
      tracker_cpu[c].push_back(ProcessCpuS() - cpu_start_s);
      if (timings[c].frames == 0) timings[c].frames = decoded;
    }
  }
  for (std::size_t c = 0; c < cuts; ++c) {
    Timing& timing = timings[c];
    timing.decode_s = Median(decode[c]);
    timing.tracker_s = Median(tracker[c]);
    timing.best_decode_s = *std::min_element(decode[c].begin(), decode[c].end());
    timing.best_tracker_s = *std::min_element(tracker[c].begin(), tracker[c].end());
    timing.decode_cpu_s = Median(decode_cpu[c]);
    timing.tracker_cpu_s = Median(tracker_cpu[c]);
  }
  return timings;
}

// Least-squares line y = intercept + slope x.
struct Line {
  double intercept = 0, slope = 0;
};
Line FitLine(const std::vector<double>& x, const std::vector<double>& y) {
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    mx += x[i] / x.size();
    my += y[i] / y.size();
  }
  double sxy = 0, sxx = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
  }
  Line line;
  line.slope = sxx > 0 ? sxy / sxx : 0.0;
  line.intercept = my - line.slope * mx;
  return line;
}

// The long recording, rendered once (~1 min of CPU) and kept: a clip of the athlete preset
// and its ground truth. Written under a temporary name and renamed, so an interrupted render
// is not taken for a finished one.
bool EnsureLongClip(const std::string& dir, std::string* clip, std::string* gt) {
  namespace fs = std::filesystem;
  const std::string stem = dir + "/athlete_" + std::to_string(kLongFrames);
  *clip = stem + ".mp4";
  *gt = stem + "_gt.csv";
  if (fs::exists(*clip) && fs::exists(*gt)) return true;
  std::printf("rendering the long clip once: athlete preset, %d frames, seed %llu -> %s\n",
              kLongFrames, static_cast<unsigned long long>(kLongSeed), clip->c_str());
  std::fflush(stdout);
  try {
    fs::create_directories(dir);
    const sphere::synth::SceneRenderer renderer(
        sphere::synth::PresetOptions("athlete", kLongFrames, kLongSeed));
    const std::string tmp_clip = stem + ".tmp.mp4", tmp_gt = stem + ".tmp_gt.csv";
    sphere::synth::WriteClip(renderer, tmp_clip, tmp_gt);
    fs::rename(tmp_gt, *gt);
    fs::rename(tmp_clip, *clip);
  } catch (const std::exception& e) {
    std::cerr << "tracker_app_bench: cannot render the long clip: " << e.what() << "\n";
    return false;
  }
  return true;
}

const char* Met(bool met) { return met ? "met" : "NOT met"; }

}  // namespace

int main(int argc, char** argv) {
  const std::string clip = argc > 2 ? argv[1] : SPHERE_SOURCE_DIR "/data/athlete_sample.mp4";
  const std::string gt = argc > 2 ? argv[2] : SPHERE_SOURCE_DIR "/data/athlete_sample_gt.csv";
  const std::int64_t clip_frames = sphere::VideoSource::Open(clip)->FrameCountHint();
  std::vector<std::int64_t> cut_frames;
  for (const std::int64_t frames : kShortFrames) {
    if (clip_frames <= 0 || frames < clip_frames) cut_frames.push_back(frames);
  }
  cut_frames.push_back(-1);  // the whole clip, last
  const std::vector<Timing> cuts = Measure(clip, gt, cut_frames, kRepetitions);
  const Timing& whole = cuts.back();
  std::string long_clip, long_gt;
  const bool have_long = EnsureLongClip(SPHERE_BENCH_CLIP_DIR, &long_clip, &long_gt);
  Timing long_run;
  if (have_long) long_run = Measure(long_clip, long_gt, {-1}, kLongRepetitions).front();

  std::printf("clip %s, %lld frames, %d repetitions (medians)\n", clip.c_str(),
              static_cast<long long>(whole.frames), kRepetitions);
  if (have_long) {
    std::printf("long %s, %lld frames, %d repetitions (medians), in the right-hand column\n",
                long_clip.c_str(), static_cast<long long>(long_run.frames), kLongRepetitions);
  }
  // The clip's figures first on each line (scripts read them there), the long clip's after.
  std::printf("decode only      %8.1f fps", whole.DecodeFps());
  if (have_long) std::printf("   long %8.1f fps", long_run.DecodeFps());
  std::printf("\nsphere_tracker   %8.1f fps   budget >= %.0f fps: %s", whole.TrackerFps(), kMinFps,
              Met(whole.TrackerFps() >= kMinFps));
  if (have_long) {
    std::printf("   long %8.1f fps: %s", long_run.TrackerFps(),
                Met(long_run.TrackerFps() >= kMinFps));
  }
  std::printf("\nratio            %8.2f       budget >= %.2f: %s", whole.Ratio(), kMinShareOfDecode,
              Met(whole.Ratio() >= kMinShareOfDecode));
  if (have_long) {
    std::printf("          long %8.2f: %s", long_run.Ratio(),
                Met(long_run.Ratio() >= kMinShareOfDecode));
  }
  std::printf("\n");
  // The least disturbed repetition of each, and the CPU per frame: what a loaded machine does
  // to the medians shows here as a gap between best and median, not in the CPU.
  std::printf("best of %d       %8.1f / %.1f fps, ratio %.2f\n", kRepetitions,
              whole.frames / whole.best_tracker_s, whole.frames / whole.best_decode_s,
              whole.best_decode_s / whole.best_tracker_s);
  if (whole.frames > 0) {
    const double per_frame_ms = 1e3 / static_cast<double>(whole.frames);
    const double tracker_cpu_ms = whole.tracker_cpu_s * per_frame_ms;
    std::printf("CPU per frame    decode only %.3f ms, sphere_tracker %.3f ms (all threads)\n",
                whole.decode_cpu_s * per_frame_ms, tracker_cpu_ms);
    // However well decoding and tracking overlap, the job cannot take less wall time than its
    // CPU time spread over every core, so the ratio cannot exceed cores x (decode-alone wall
    // time per frame) / (sphere_tracker CPU per frame). A ceiling below the budget says the
    // budget needs less CPU per frame (decode + track), which no balance between the threads
    // gives. Meaningful on an otherwise idle machine only: other jobs stretch the decode-alone
    // wall time, not the CPU, and push the ceiling up.
    const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
    const double decode_wall_ms = whole.decode_s * per_frame_ms;
    const double ceiling = cores * decode_wall_ms / tracker_cpu_ms;
    std::printf(
        "ratio ceiling    %8.2f       (%u cores x %.3f ms decode-alone wall / %.3f ms CPU; "
        "idle machine only)\n",
        ceiling, cores, decode_wall_ms, tracker_cpu_ms);
  }
  if (cuts.size() >= 2) {
    std::vector<double> frames, tracker_ms, decode_ms;
    std::string points;
    for (const Timing& cut : cuts) {
      frames.push_back(static_cast<double>(cut.frames));
      tracker_ms.push_back(1e3 * cut.tracker_s);
      decode_ms.push_back(1e3 * cut.decode_s);
      char point[64];
      std::snprintf(point, sizeof(point), "%s%lld: %.1f / %.1f", points.empty() ? "" : ", ",
                    static_cast<long long>(cut.frames), 1e3 * cut.tracker_s, 1e3 * cut.decode_s);
      points += point;
    }
    const Line tracker = FitLine(frames, tracker_ms), decode = FitLine(frames, decode_ms);
    std::printf("frames: ms       %s (sphere_tracker / decode only, medians)\n", points.c_str());
    std::printf(
        "start-up fit     sphere_tracker %.1f ms + %.3f ms/frame, decode only %.1f ms + "
        "%.3f ms/frame\n",
        tracker.intercept, tracker.slope, decode.intercept, decode.slope);
    std::printf(
        "steady ratio     %8.2f       (decode's ms/frame over the tool's: the ratio "
        "without the fixed cost of a run)\n",
        tracker.slope > 0 ? decode.slope / tracker.slope : 0.0);
  }
  return 0;
}
