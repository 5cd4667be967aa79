// sphere_tracker against every kind of bad input a lab can hand it, through the real binary:
// each case asserts the exit code (design: 0 ok, 2 bad input or usage, 1 internal error) and the
// words the message must contain, so it says what is wrong, where, and what to do. Also: no data
// lost on SIGINT/SIGTERM, and the binary's CSV equals the library's called frame by frame.
//
// With SPHERE_BAD_INPUTS_MD=path in the environment, the run writes the table of the bad inputs
// tried, with the message each printed, to that path (data/results/bad_inputs.md is made so).
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "sphere/engine.hpp"
#include "sphere/tracker_app.hpp"
#include "sphere/trajectory_io.hpp"
#include "sphere/video_source.hpp"

namespace sphere {
namespace {

namespace fs = std::filesystem;

constexpr int kClipFrames = 40;
constexpr int kLongClipFrames = 1500;  // long enough that a signal lands mid-run, even under ASan
constexpr int kMarkerCount = 3;
constexpr int kRowsBeforeSignal = 100 * kMarkerCount;  // ~100 finished frames, then the signal
const cv::Size kClipSize(320, 240);

// Where marker i is on frame t: slow loops, far apart, inside the frame.
Circle MarkerAt(int i, int t) {
  const double phase = 2.0 * M_PI * t / 200.0 + i;
  return Circle{70.0 + 90.0 * i + 25.0 * std::sin(phase), 120.0 + 40.0 * std::cos(phase),
                10.0 + 2.0 * i};
}

// Bright gray balls on a dark noisy floor, drawn anti-aliased at 1/16 px (the centre of pixel
// (col,row) is (col,row), as cv::circle draws it).
cv::Mat ClipFrame(int t, int markers = kMarkerCount) {
  cv::Mat frame(kClipSize, CV_8UC3, cv::Scalar::all(40));
  cv::Mat noise(kClipSize, CV_8UC3);
  cv::RNG rng(500 + t % 16);  // fixed seed; 16 floors, cycled
  rng.fill(noise, cv::RNG::UNIFORM, cv::Scalar::all(0), cv::Scalar::all(10));
  frame += noise;
  constexpr int kShift = 4;
  for (int i = 0; i < markers; ++i) {
    const Circle c = MarkerAt(i, t);
    cv::circle(frame,
               cv::Point(static_cast<int>(std::lround(c.cx * 16)),
                         static_cast<int>(std::lround(c.cy * 16))),
               static_cast<int>(std::lround(c.r * 16)), cv::Scalar(210, 215, 220), cv::FILLED,
               cv::LINE_AA, kShift);
  }
  return frame;
}

std::string InitText(int t = 0) {
  std::ostringstream text;
  for (int i = 0; i < kMarkerCount; ++i) {
    const Circle c = MarkerAt(i, t);
    text << (i ? ";" : "") << c.cx << "," << c.cy << "," << c.r;
  }
  return text.str();
}

void WriteVideo(const std::string& path, int frames, const char* fourcc = "MJPG",
                int markers = kMarkerCount) {
  cv::VideoWriter writer(path, cv::CAP_FFMPEG,
                         cv::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]), 240.0,
                         kClipSize);
  ASSERT_TRUE(writer.isOpened()) << "cannot write " << path;
  for (int t = 0; t < frames; ++t) writer.write(ClipFrame(t, markers));
}

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

std::string ReadText(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  std::stringstream text;
  text << file.rdbuf();
  return text.str();
}

bool Contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

std::string ShellQuote(const std::string& arg) {
  std::string out = "'";
  for (char c : arg) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

struct RunResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs the real sphere_tracker. `as_nobody`: drop root (permissions do not bind root).
RunResult RunTracker(const std::vector<std::string>& args, bool as_nobody = false) {
  std::string command;
  if (as_nobody && ::geteuid() == 0)
    command = "setpriv --reuid=65534 --regid=65534 --clear-groups ";
  command += ShellQuote(SPHERE_TRACKER_APP);
  for (const std::string& a : args) command += " " + ShellQuote(a);
  command += " 2>&1";
  RunResult result;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) return result;
  char buffer[4096];
  std::size_t n = 0;
  while ((n = std::fread(buffer, 1, sizeof(buffer), pipe)) > 0) result.output.append(buffer, n);
  const int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return result;
}

// Rows of a trajectory CSV grouped by frame.
std::map<std::int64_t, int> RowsPerFrame(const std::vector<TrajectoryRow>& rows) {
  std::map<std::int64_t, int> counts;
  for (const TrajectoryRow& r : rows) ++counts[r.frame];
  return counts;
}

// ---- The inputs, made once for the whole suite in a fresh temporary folder. ----
class Inputs {
 public:
  static Inputs& Get() {
    static Inputs inputs;
    return inputs;
  }
  // The path of `name` in the folder, made first if it is one of the lazily made inputs.
  std::string Path(const std::string& name) const {
    const auto maker = makers_.find(name.substr(0, name.find('/')));
    if (maker != makers_.end() && made_.insert(maker->first).second) maker->second();
    return Raw(name);
  }
  const fs::path& Dir() const { return dir_; }
  ~Inputs() { fs::remove_all(dir_); }

 private:
  Inputs() {
    dir_ = fs::temp_directory_path() / ("sphere_tracker_app_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                              fs::perms::others_all);
    // Videos and sequences are made when a test first asks for them: ctest runs every test in
    // a process of its own, which should not pay for all of them.
    makers_["clip.avi"] = [this] { WriteVideo(Raw("clip.avi"), kClipFrames); };
    makers_["blank.avi"] = [this] { WriteVideo(Raw("blank.avi"), 5, "MJPG", 0); };
    makers_["zero.avi"] = [this] { WriteVideo(Raw("zero.avi"), 0); };
    makers_["locked.avi"] = [this] {
      WriteVideo(Raw("locked.avi"), 5);
      ::chmod(Raw("locked.avi").c_str(), 0);
    };
    makers_["truncated.avi"] = [this] {
      WriteVideo(Raw("truncated.avi"), 60);
      fs::resize_file(Raw("truncated.avi"), fs::file_size(Raw("truncated.avi")) * 6 / 10);
    };
    makers_["cut_off.mp4"] = [this] {
      WriteVideo(Raw("cut_off.mp4"), 30, "mp4v");
      fs::resize_file(Raw("cut_off.mp4"), fs::file_size(Raw("cut_off.mp4")) / 2);
    };
    makers_["corrupt.mkv"] = [this] {
      WriteVideo(Raw("corrupt.mkv"), 60, "FFV1");
      const auto size = fs::file_size(Raw("corrupt.mkv"));
      std::fstream file(Raw("corrupt.mkv"), std::ios::in | std::ios::out | std::ios::binary);
      file.seekp(static_cast<std::streamoff>(size * 45 / 100));
      std::mt19937 rng(7);  // fixed seed
      for (std::uintmax_t i = 0; i < size / 10; ++i) file.put(static_cast<char>(rng() & 0xff));
    };
    makers_["gap"] = [this] {
      MakeSequence("gap", [](int t, cv::Mat* f) { *f = t == 4 ? cv::Mat() : ClipFrame(t); });
    };
    makers_["resize"] = [this] {
      MakeSequence("resize", [](int t, cv::Mat* f) {
        *f = ClipFrame(t);
        if (t >= 5) cv::resize(*f, *f, cv::Size(160, 120), 0, 0, cv::INTER_AREA);
      });
    };
    makers_["gray"] = [this] {
      MakeSequence("gray",
                   [](int t, cv::Mat* f) { cv::cvtColor(ClipFrame(t), *f, cv::COLOR_BGR2GRAY); });
    };
    makers_["deep"] = [this] {
      MakeSequence("deep", [](int t, cv::Mat* f) { ClipFrame(t).convertTo(*f, CV_16UC3, 257.0); });
    };
    makers_["bgra"] = [this] {
      MakeSequence("bgra",
                   [](int t, cv::Mat* f) { cv::cvtColor(ClipFrame(t), *f, cv::COLOR_BGR2BGRA); });
    };
    makers_["badfirst"] = [this] {
      fs::create_directories(dir_ / "badfirst");
      WriteText(Raw("badfirst/000000.png"), "not a png");
      cv::imwrite(Raw("badfirst/000001.png"), ClipFrame(1));
    };
    fs::create_directories(dir_ / "nothing");
    WriteText(Path("notes.mp4"), "hello, this is a text file and not a video\n");
    WriteText(Path("empty.mp4"), "");

    WriteText(Path("unknown_key.yaml"), "%YAML:1.0\n---\nengine:\n  max_markerz: 4\n");
    WriteText(Path("wrong_type.yaml"), "%YAML:1.0\n---\nengine:\n  max_markers: \"many\"\n");
    WriteText(Path("out_of_range.yaml"), "%YAML:1.0\n---\nengine:\n  max_markers: 500\n");
    WriteText(Path("syntax.yaml"), "%YAML:1.0\n---\nengine: [max_markers: 4\n  : :\n");
    WriteText(Path("empty.yaml"), "\n");
    WriteText(Path("unknown_key.json"), "{ \"engine\": { \"max_markerz\": 4 } }\n");
    WriteText(Path("wrong_type.json"), "{ \"engine\": { \"max_markers\": [1, 2] } }\n");
    WriteText(Path("out_of_range.json"), "{ \"engine\": { \"max_coast_s\": -1.0 } }\n");
    WriteText(Path("not_config.txt"), "max_markers = 4\n");
    // The keys the calibrator writes for the full-frame checks and the refiner's edge width.
    WriteText(Path("negative_shading_snr.yaml"),
              "%YAML:1.0\n---\ndetection:\n  min_shading_snr: -1\n");
    WriteText(Path("merged_hough_string.yaml"),
              "%YAML:1.0\n---\ndetection:\n  merged_blob_hough: \"yes\"\n");
    WriteText(Path("zero_turn_speed.yaml"),
              "%YAML:1.0\n---\nengine:\n  turn_min_speed_px_per_frame: 0\n");
    WriteText(Path("negative_edge_sigma.json"),
              "{ \"detection\": { \"refinement\": { \"max_edge_sigma_px\": -2.0 } } }\n");
    fs::copy_file(SPHERE_SOURCE_DIR "/tests/fuzz/corpus/config/crash_length_error.yaml",
                  Path("parser_gives_up.yaml"));
    fs::copy_file(SPHERE_SOURCE_DIR "/tests/fuzz/corpus/config/hang_fifth.yaml",
                  Path("parser_loops.yaml"));

    WriteText(Path("malformed_gt.csv"),
              "frame,id,cx,cy,r,visible\n0,0,70,120,10,1\n0,1,16x,120,12,1\n");
    WriteText(Path("header_only_gt.csv"), "frame,id,cx,cy,r,visible\n");
    WriteText(Path("bad_header_gt.csv"), "f,i,x,y\n0,0,1,2\n");
  }

  void MakeSequence(const std::string& name, const std::function<void(int, cv::Mat*)>& make) {
    fs::create_directories(dir_ / name);
    for (int t = 0; t < 12; ++t) {
      cv::Mat frame;
      make(t, &frame);
      if (frame.empty()) continue;
      char file[32];
      std::snprintf(file, sizeof(file), "/%06d.png", t);
      cv::imwrite(Raw(name + file), frame);
    }
  }

  std::string Raw(const std::string& name) const { return (dir_ / name).string(); }

  fs::path dir_;
  std::map<std::string, std::function<void()>> makers_;
  mutable std::set<std::string> made_;
};

// ---- The table of bad inputs. ----
struct BadInput {
  std::string kind;
  std::function<std::vector<std::string>(const Inputs&)> args;
  int expected_exit;
  std::vector<std::string> must_contain;  // words the message must hold (what, where, what to do)
  bool as_nobody = false;
  // Further checks on the outputs, given the outputs folder.
  std::function<void(const Inputs&, const RunResult&)> check = nullptr;
};

std::vector<std::string> Out(const Inputs& in, const std::string& name) {
  return {"--out", in.Path("out_" + name + ".csv"), "--quiet"};
}
// Without --quiet: warnings about damaged input and the end-of-run summary are printed.
std::vector<std::string> Loud(const Inputs& in, const std::string& name) {
  return {"--out", in.Path("out_" + name + ".csv")};
}

std::vector<std::string> Join(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// A run that goes on past an input problem: the CSV has whole frames, the summary lists it.
void ExpectGoodCsvAndProblemInSummary(const Inputs& in, const std::string& name,
                                      const std::string& problem_words) {
  const std::vector<TrajectoryRow> rows = ReadTrajectoryCsv(in.Path("out_" + name + ".csv"));
  EXPECT_FALSE(rows.empty());
  const std::string summary = ReadText(in.Path("summary_" + name + ".json"));
  EXPECT_TRUE(Contains(summary, "\"input_problems\": [\"")) << summary;
  if (!problem_words.empty()) {
    EXPECT_TRUE(Contains(summary, problem_words)) << summary;
  }
}

const std::vector<BadInput>& BadInputs() {
  static const std::vector<BadInput> cases = {
      {"missing file",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("nope.mp4")}; },
       2,
       {"nope.mp4"}},
      {"folder instead of a video",
       [](const Inputs& in) { return std::vector<std::string>{in.Dir().string()}; },
       2,
       {"is a folder", "%06d"}},
      {"unreadable file (no permission)",
       [](const Inputs& in) { return Join({in.Path("locked.avi")}, Out(in, "locked")); },
       2,
       {"locked.avi", "cannot be read"},
       true},
      {"text file named .mp4",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("notes.mp4")}; },
       2,
       {"notes.mp4", "is not a video"}},
      {"zero-byte file",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("empty.mp4")}; },
       2,
       {"empty.mp4", "0 bytes"}},
      {"zero-length video (container, no frame)",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("zero.avi")}; },
       2,
       {"zero.avi", "no decodable frame"}},
      {"mp4 cut off before its index",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("cut_off.mp4")}; },
       2,
       {"cut_off.mp4", "cut off"}},
      {"truncated video: frames up to the damage tracked, damage reported",
       [](const Inputs& in) {
         return Join({in.Path("truncated.avi"), "--init", InitText(), "--summary",
                      in.Path("summary_truncated.json")},
                     Loud(in, "truncated"));
       },
       0,
       {"truncated", "frame "},
       false,
       [](const Inputs& in, const RunResult&) {
         const auto frames = RowsPerFrame(ReadTrajectoryCsv(in.Path("out_truncated.csv")));
         EXPECT_GT(frames.size(), 10u);
         EXPECT_LT(frames.size(), 60u);
         ExpectGoodCsvAndProblemInSummary(in, "truncated",
                                          "frame " + std::to_string(frames.size()));
       }},
      {"corrupt stretch in the middle of a video",
       [](const Inputs& in) {
         return Join({in.Path("corrupt.mkv"), "--init", InitText(), "--summary",
                      in.Path("summary_corrupt.json")},
                     Loud(in, "corrupt"));
       },
       0,
       {"corrupt.mkv", "frame"},
       false,
       [](const Inputs& in, const RunResult&) {
         ExpectGoodCsvAndProblemInSummary(in, "corrupt", "");
       }},
      {"image sequence with a missing frame",
       [](const Inputs& in) {
         return Join({in.Path("gap/%06d.png"), "--init", InitText(), "--summary",
                      in.Path("summary_gap.json")},
                     Loud(in, "gap"));
       },
       0,
       {"000004.png", "(frame 4)"},
       false,
       [](const Inputs& in, const RunResult&) {
         const auto frames = RowsPerFrame(ReadTrajectoryCsv(in.Path("out_gap.csv")));
         EXPECT_EQ(frames.count(4), 0u) << "the missing frame has no rows";
         EXPECT_EQ(frames.count(5), 1u) << "tracking goes on after the gap";
         EXPECT_EQ(frames.size(), 11u);
         ExpectGoodCsvAndProblemInSummary(in, "gap", "(frame 4)");
       }},
      {"resolution change mid-stream",
       [](const Inputs& in) {
         return Join({in.Path("resize/%06d.png"), "--init", InitText(), "--summary",
                      in.Path("summary_resize.json")},
                     Loud(in, "resize"));
       },
       0,
       {"(frame 5) is 160x120", "320x240"},
       false,
       [](const Inputs& in, const RunResult&) {
         ExpectGoodCsvAndProblemInSummary(in, "resize", "(frame 5)");
         EXPECT_EQ(RowsPerFrame(ReadTrajectoryCsv(in.Path("out_resize.csv"))).size(), 12u)
             << "every frame has rows, those of the new size with the markers lost";
       }},
      {"gray 8-bit frames (tracked)",
       [](const Inputs& in) {
         return Join({in.Path("gray/%06d.png"), "--init", InitText()}, Out(in, "gray"));
       },
       0,
       {},
       false,
       [](const Inputs& in, const RunResult&) {
         EXPECT_EQ(RowsPerFrame(ReadTrajectoryCsv(in.Path("out_gray.csv"))).size(), 12u);
       }},
      {"16-bit frames (tracked)",
       [](const Inputs& in) {
         return Join({in.Path("deep/%06d.png"), "--init", InitText()}, Out(in, "deep"));
       },
       0,
       {},
       false,
       [](const Inputs& in, const RunResult&) {
         EXPECT_EQ(RowsPerFrame(ReadTrajectoryCsv(in.Path("out_deep.csv"))).size(), 12u);
       }},
      {"4-channel BGRA frames (tracked)",
       [](const Inputs& in) {
         return Join({in.Path("bgra/%06d.png"), "--init", InitText()}, Out(in, "bgra"));
       },
       0,
       {},
       false,
       [](const Inputs& in, const RunResult&) {
         EXPECT_EQ(RowsPerFrame(ReadTrajectoryCsv(in.Path("out_bgra.csv"))).size(), 12u);
       }},
      {"image pattern matching no file",
       [](const Inputs& in) { return std::vector<std::string>{in.Path("nothing/%06d.png")}; },
       2,
       {"%06d.png"}},
      {"undecodable first image of a sequence",
       [](const Inputs& in) { return Join({in.Path("badfirst/%06d.png")}, Out(in, "badfirst")); },
       2,
       {"000000.png"}},
      {"camera index that does not exist",
       [](const Inputs&) { return std::vector<std::string>{"9"}; },
       2,
       {"camera 9"}},
      {"video without any marker (automatic acquisition)",
       [](const Inputs& in) {
         return Join({in.Path("blank.avi")}, {"--out", in.Path("out_blank.csv")});
       },
       2,
       {"no marker found", "--init"}},
      {"config file missing",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config", in.Path("none.yaml")};
       },
       2,
       {"none.yaml", "cannot be opened"}},
      {"config file empty",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config", in.Path("empty.yaml")};
       },
       2,
       {"empty.yaml", "is empty"}},
      {"config neither YAML nor JSON",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("not_config.txt")};
       },
       2,
       {"not_config.txt", "syntax error at line", "expected YAML"}},
      {"YAML config syntax error",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config", in.Path("syntax.yaml")};
       },
       2,
       {"syntax.yaml", "syntax error at line 4"}},
      {"YAML config on which OpenCV's parser throws std::length_error (found by config_fuzzer)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("parser_gives_up.yaml")};
       },
       2,
       {"parser_gives_up.yaml", "syntax error", "line without a key"}},
      {"YAML config on which OpenCV's parser loops for ever (found by config_fuzzer)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("parser_loops.yaml")};
       },
       2,
       {"parser_loops.yaml", "line 3", "'---' may only stand alone"}},
      {"YAML config unknown key",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("unknown_key.yaml")};
       },
       2,
       {"unknown_key.yaml", "max_markerz"}},
      {"YAML config wrong type",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("wrong_type.yaml")};
       },
       2,
       {"wrong_type.yaml", "max_markers", "must be"}},
      {"YAML config value out of range",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("out_of_range.yaml")};
       },
       2,
       {"out_of_range.yaml", "max_markers", "500"}},
      {"JSON config unknown key",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("unknown_key.json")};
       },
       2,
       {"unknown_key.json", "max_markerz"}},
      {"JSON config wrong type",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("wrong_type.json")};
       },
       2,
       {"wrong_type.json", "max_markers", "must be"}},
      {"JSON config value out of range",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("out_of_range.json")};
       },
       2,
       {"out_of_range.json", "max_coast_s"}},
      {"YAML config: negative detection.min_shading_snr",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("negative_shading_snr.yaml")};
       },
       2,
       {"negative_shading_snr.yaml", "min_shading_snr", "-1", ">= 0"}},
      {"YAML config: detection.merged_blob_hough given a string",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("merged_hough_string.yaml")};
       },
       2,
       {"merged_hough_string.yaml", "detection.merged_blob_hough", "true, false"}},
      {"YAML config: engine.turn_min_speed_px_per_frame of 0",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("zero_turn_speed.yaml")};
       },
       2,
       {"zero_turn_speed.yaml", "turn_min_speed_px_per_frame", "> 0"}},
      {"JSON config: negative detection.refinement.max_edge_sigma_px",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--config",
                                         in.Path("negative_edge_sigma.json")};
       },
       2,
       {"negative_edge_sigma.json", "max_edge_sigma_px", "-2"}},
      {"--init-file: malformed CSV row (line:column)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init-file",
                                         in.Path("malformed_gt.csv")};
       },
       2,
       {"malformed_gt.csv:3:"}},
      {"--init-file: bad header",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init-file",
                                         in.Path("bad_header_gt.csv")};
       },
       2,
       {"bad_header_gt.csv:1:"}},
      {"--init-file: header only, no rows",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init-file",
                                         in.Path("header_only_gt.csv")};
       },
       2,
       {"header_only_gt.csv", "no rows"}},
      {"--init-file: file missing",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init-file", in.Path("none.csv")};
       },
       2,
       {"none.csv"}},
      {"--init: circle outside the frame",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", "70,120,10;900,50,12"};
       },
       2,
       {"circle 1", "is not inside the 320x240 frame"}},
      {"--init: two numbers instead of three",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", "70,120"};
       },
       2,
       {"--init", "exactly three numbers"}},
      {"--init: not a number",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", "70,abc,10"};
       },
       2,
       {"--init", "\"abc\" is not a number"}},
      {"--init: negative radius",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", "70,120,-3"};
       },
       2,
       {"--init", "> 0"}},
      {"--init: empty text",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", " ; "};
       },
       2,
       {"--init", "no circle"}},
      {"--markers 5 when 3 markers exist (tracks those found)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--markers", "5", "--out",
                                         in.Path("out_more.csv")};
       },
       0,
       {"asked for 5 markers, found 3"}},
      {"--markers 0",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--markers", "0"};
       },
       2,
       {"--markers"}},
      {"--markers 100",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--markers", "100"};
       },
       2,
       {"--markers", "100"}},
      {"--markers not a number",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--markers", "six"};
       },
       2,
       {"--markers", "six"}},
      // Missing output folders are created; one that cannot be (a file stands in its place)
      // is a clear error.
      {"--out in a folder that cannot be created",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", InitText(), "--out",
                                         in.Path("notes.mp4/t.csv")};
       },
       2,
       {"notes.mp4/t.csv"}},
      {"--summary in a folder that cannot be created (found before tracking)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"),
                                         "--init",
                                         InitText(),
                                         "--out",
                                         in.Path("out_summary.csv"),
                                         "--summary",
                                         in.Path("notes.mp4/s.json")};
       },
       2,
       {"notes.mp4/s.json"},
       false,
       [](const Inputs& in, const RunResult&) {
         EXPECT_FALSE(fs::exists(in.Path("out_summary.csv"))) << "nothing tracked before the error";
       }},
      {"--overlay in a folder that cannot be created",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"),
                                         "--init",
                                         InitText(),
                                         "--out",
                                         in.Path("out_ov.csv"),
                                         "--overlay",
                                         in.Path("notes.mp4/o.mp4")};
       },
       2,
       {"notes.mp4/o.mp4", "overlay"}},
      {"--init with --init-file (conflict)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", InitText(), "--init-file",
                                         in.Path("header_only_gt.csv")};
       },
       2,
       {"--init", "excludes"}},
      {"--init with --markers (conflict)",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--init", InitText(), "--markers",
                                         "3"};
       },
       2,
       {"--init", "excludes"}},
      {"unknown option",
       [](const Inputs& in) {
         return std::vector<std::string>{in.Path("clip.avi"), "--fast"};
       },
       2,
       {"--fast"}},
      {"no INPUT given",
       [](const Inputs&) { return std::vector<std::string>{"--quiet"}; },
       2,
       {"INPUT", "required"}},
  };
  return cases;
}

struct TableRow {
  std::string kind, command, output;
  int exit_code;
};
std::vector<TableRow>& Table() {
  static std::vector<TableRow> rows;
  return rows;
}

// Writes the table when asked, once every case has run.
class TableWriter : public ::testing::Environment {
 public:
  void TearDown() override {
    const char* path = std::getenv("SPHERE_BAD_INPUTS_MD");
    if (path == nullptr || Table().empty()) return;
    std::ofstream md(path);
    md << "# Bad inputs tried on sphere_tracker\n\n"
       << "Generated by `SPHERE_BAD_INPUTS_MD=$PWD/data/results/bad_inputs.md "
          "build/release/tests/tracker_app_test --gtest_filter='BadInputs*'`: each row is one case "
          "of tests/tracker_app_test.cpp, run through the real binary; `$T` is the test's "
          "temporary folder. Exit codes: 0 ok, 2 bad input or usage, 1 internal error.\n\n"
       << "| # | bad input | command | exit | message printed |\n|---|---|---|---|---|\n";
    int n = 0;
    for (const TableRow& row : Table()) {
      std::string message = row.output;
      while (!message.empty() && message.back() == '\n') message.pop_back();
      std::string cell;
      for (char c : message) {
        if (c == '|')
          cell += "\\|";
        else if (c == '\n')
          cell += "<br>";
        else
          cell += c;
      }
      if (cell.empty()) cell = "(nothing: success, no message)";
      md << "| " << ++n << " | " << row.kind << " | `" << row.command << "` | " << row.exit_code
         << " | " << cell << " |\n";
    }
  }
};
const auto* const kTableWriter = ::testing::AddGlobalTestEnvironment(new TableWriter);

class BadInputsTest : public ::testing::TestWithParam<std::size_t> {};

TEST_P(BadInputsTest, ExitCodeAndMessage) {
  const BadInput& bad = BadInputs()[GetParam()];
  const Inputs& in = Inputs::Get();
  const std::vector<std::string> args = bad.args(in);
  const RunResult result = RunTracker(args, bad.as_nobody);
  SCOPED_TRACE(bad.kind);
  EXPECT_EQ(result.exit_code, bad.expected_exit) << result.output;
  for (const std::string& word : bad.must_contain) {
    EXPECT_TRUE(Contains(result.output, word)) << "missing \"" << word << "\" in:\n"
                                               << result.output;
  }
  if (bad.expected_exit != 0) {
    EXPECT_TRUE(Contains(result.output, "sphere_tracker") || Contains(result.output, "--help"))
        << "the message says which tool: " << result.output;
  }
  if (bad.check) bad.check(in, result);

  std::string command = "sphere_tracker";
  for (const std::string& a : args) command += " " + a;
  const std::string dir = in.Dir().string();
  for (std::size_t at = command.find(dir); at != std::string::npos; at = command.find(dir))
    command.replace(at, dir.size(), "$T");
  std::string output = result.output;
  for (std::size_t at = output.find(dir); at != std::string::npos; at = output.find(dir))
    output.replace(at, dir.size(), "$T");
  Table().push_back({bad.kind, command, output, result.exit_code});
}

INSTANTIATE_TEST_SUITE_P(BadInputs, BadInputsTest,
                         ::testing::Range<std::size_t>(0, BadInputs().size()));

TEST(BadInputsCountTest, AtLeastTwentyFiveKinds) {
  constexpr std::size_t kMinKinds = 25;
  EXPECT_GE(BadInputs().size(), kMinKinds);
}

// ---- No data lost: a signal mid-run keeps every finished frame, the summary says partial. ----
class InterruptTest : public ::testing::TestWithParam<int> {};

TEST_P(InterruptTest, SignalKeepsEveryFinishedFrameAndMarksSummaryPartial) {
  const int signal_number = GetParam();
  const Inputs& in = Inputs::Get();
  const std::string clip = in.Path("long.avi");
  if (!fs::exists(clip)) WriteVideo(clip, kLongClipFrames);
  const std::string name = signal_number == SIGINT ? "sigint" : "sigterm";
  const std::string csv = in.Path(name + ".csv");
  const std::string summary = in.Path(name + ".json");
  fs::remove(csv);
  const std::string init = InitText();

  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::execl(SPHERE_TRACKER_APP, SPHERE_TRACKER_APP, clip.c_str(), "--init", init.c_str(), "--out",
            csv.c_str(), "--summary", summary.c_str(), "--quiet", static_cast<char*>(nullptr));
    std::_Exit(127);
  }
  // Wait for ~100 finished frames in the CSV, then interrupt.
  bool signalled = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string text = ReadText(csv);
    if (std::count(text.begin(), text.end(), '\n') > kRowsBeforeSignal) {
      ::kill(child, signal_number);
      signalled = true;
      break;
    }
    if (::waitpid(child, &status, WNOHANG) == child) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ASSERT_TRUE(signalled) << "the run ended (or stalled) before the signal could be sent";
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << WTERMSIG(status);
  EXPECT_EQ(WEXITSTATUS(status), 0);

  const std::string text = ReadText(csv);
  ASSERT_FALSE(text.empty());
  EXPECT_EQ(text.back(), '\n') << "the CSV ends with a whole row";
  const std::vector<TrajectoryRow> rows = ReadTrajectoryCsv(csv);  // throws on a partial row
  const auto frames = RowsPerFrame(rows);
  ASSERT_FALSE(frames.empty());
  std::int64_t expected_frame = 0;
  for (const auto& [frame, count] : frames) {
    EXPECT_EQ(frame, expected_frame++) << "frames are contiguous from 0";
    EXPECT_EQ(count, kMarkerCount) << "frame " << frame << " is complete";
  }
  EXPECT_LT(frames.size(), static_cast<std::size_t>(kLongClipFrames)) << "the run was cut short";

  const std::string json = ReadText(summary);
  EXPECT_TRUE(Contains(json, "\"partial\": true")) << json;
  EXPECT_TRUE(Contains(json, "\"interrupted\": true")) << json;
  EXPECT_TRUE(Contains(json, "\"frames\": " + std::to_string(frames.size()) + ",")) << json;
  EXPECT_FALSE(fs::exists(summary + ".tmp")) << "the summary is renamed into place";
  std::cout << name << ": " << frames.size() << " of " << kLongClipFrames
            << " frames finished and kept\n";
}

INSTANTIATE_TEST_SUITE_P(Signals, InterruptTest, ::testing::Values(SIGINT, SIGTERM),
                         [](const ::testing::TestParamInfo<int>& info) {
                           return std::string(info.param == SIGINT ? "SIGINT" : "SIGTERM");
                         });

// ---- An image sequence carries no frame rate: --fps gives it. ----
TEST(TrackerAppFrameRateTest, ImageSequenceTimestampsFollowTheFpsOption) {
  // Not the 240 fps default: a rate a low-speed camera records at, so that a timestamp off by
  // the default's scale (~10x) or by a frame shows.
  constexpr double kFps = 25.0;
  constexpr double kTimeTolerance_s = 1e-6;  // the CSV writes 6 decimals
  const Inputs& in = Inputs::Get();
  const std::string csv = in.Path("fps_sequence.csv");
  const RunResult run = RunTracker({in.Path("gray/%06d.png"), "--init", InitText(), "--fps",
                                    std::to_string(kFps), "--out", csv, "--quiet"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const std::vector<TrajectoryRow> rows = ReadTrajectoryCsv(csv);
  ASSERT_FALSE(rows.empty());
  for (const TrajectoryRow& row : rows) {
    EXPECT_NEAR(row.time_s, static_cast<double>(row.frame) / kFps, kTimeTolerance_s)
        << "frame " << row.frame;
  }
  const RunResult zero =
      RunTracker({in.Path("gray/%06d.png"), "--init", InitText(), "--fps", "0", "--quiet"});
  EXPECT_EQ(zero.exit_code, 2) << zero.output;  // bad usage
  EXPECT_NE(zero.output.find("--fps"), std::string::npos) << zero.output;
}

// A library caller sets TrackerAppOptions::fps without CLI11's range check in front of it: a
// negative or NaN rate must be refused (exit 2, the message naming the option), not replaced by
// the 240 fps default, which would time every per-second bound of the engine wrongly.
TEST(TrackerAppFrameRateTest, LibraryCallerWithANegativeOrNanRateIsRefused) {
  const Inputs& in = Inputs::Get();
  for (const double bad_fps : {-25.0, std::nan(""), 1e9}) {
    TrackerAppOptions options;
    options.input = in.Path("gray/%06d.png");
    options.init_circles = InitText();
    options.out_csv = in.Path("bad_fps.csv");
    options.quiet = true;
    options.fps = bad_fps;
    testing::internal::CaptureStderr();
    const int exit_code = RunTrackerApp(options);
    const std::string message = testing::internal::GetCapturedStderr();
    EXPECT_EQ(exit_code, kExitBadInput) << "fps " << bad_fps << ": " << message;
    EXPECT_NE(message.find("TrackerAppOptions::fps"), std::string::npos) << message;
  }
}

// ---- The binary and the library called frame by frame write the same CSV. ----
TEST(TrackerAppEquivalenceTest, BinaryCsvEqualsLibraryFrameByFrame) {
  const Inputs& in = Inputs::Get();
  const std::string clip = in.Path("clip.avi");
  const std::string app_csv = in.Path("equivalence_app.csv");
  const std::string lib_csv = in.Path("equivalence_lib.csv");
  const RunResult run = RunTracker({clip, "--init", InitText(), "--out", app_csv, "--quiet"});
  ASSERT_EQ(run.exit_code, 0) << run.output;

  std::unique_ptr<VideoSource> source = VideoSource::Open(clip);
  std::unique_ptr<Engine> engine = Engine::Create(Engine::Options{});
  TrajectoryCsvWriter writer(lib_csv);
  auto write = [&](const FrameResult& result) {
    for (const MarkerState& m : result.markers) writer.Write(ToTrajectoryRow(result, m));
    writer.EndFrame();
  };
  cv::Mat frame;
  std::int64_t index = 0;
  double time_s = 0;
  std::string message;
  bool first = true;
  for (;;) {
    const VideoSource::ReadStatus status = source->Read(&frame, &index, &time_s, &message);
    if (status == VideoSource::ReadStatus::kEnd) break;
    ASSERT_EQ(status, VideoSource::ReadStatus::kFrame) << message;
    if (first) {
      // The same text the binary parsed, so both start from identical doubles.
      std::vector<Circle> parsed;
      std::stringstream items(InitText());
      std::string item;
      while (std::getline(items, item, ';')) {
        Circle c{};
        ASSERT_EQ(std::sscanf(item.c_str(), "%lf,%lf,%lf", &c.cx, &c.cy, &c.r), 3);
        parsed.push_back(c);
      }
      engine->Init(frame, time_s, parsed, {}, index);
      write(engine->InitialResult());
      first = false;
    } else {
      write(engine->Process(frame, time_s, index));
    }
  }
  writer.Close();
  const std::string app_text = ReadText(app_csv);
  const std::string lib_text = ReadText(lib_csv);
  EXPECT_EQ(RowsPerFrame(ReadTrajectoryCsv(app_csv)).size(), static_cast<std::size_t>(kClipFrames));
  EXPECT_EQ(app_text, lib_text) << "the binary and the library disagree";
}

}  // namespace
}  // namespace sphere
