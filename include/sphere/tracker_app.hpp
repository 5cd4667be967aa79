// The work of the sphere_tracker command, as a library function so tests run it in-process.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "sphere/types.hpp"

namespace sphere {

inline constexpr int kExitOk = 0;
inline constexpr int kExitInternalError = 1;
inline constexpr int kExitBadInput = 2;  // bad input or usage; the message says what and where

struct TrackerAppOptions {
  std::string input;         // video file, image-sequence pattern or camera index
  std::string config_path;   // engine config (YAML/JSON); empty = defaults
  std::string init_circles;  // "x,y,r;x,y,r"; empty = not given
  std::string init_file;     // CSV whose first frame's rows initialise the markers
  int markers = 0;           // automatic acquisition count; 0 = the config's max_markers
  // fps of an input that carries no frame rate (an image sequence, a container without a valid
  // one); its timestamps are frame index / fps. 0 = VideoSource's default (240). (0, 100000].
  double fps = 0.0;
  std::string out_csv;           // trajectory CSV; empty = <input stem>_trajectory.csv beside it
  std::string summary_json;      // summary JSON; empty = none
  std::string overlay_video;     // overlay video; empty = none
  bool smooth = false;           // offline RTS pass: the CSV is rewritten smoothed at the end
  bool quiet = false;            // no progress bar, no summary on stderr
  std::int64_t max_frames = -1;  // stop after this many frames; -1 = all (tests, benchmarks)
};

// Runs a whole tracking job and returns the process exit code. Messages go to stderr.
// SIGINT/SIGTERM (or `*stop_request` becoming true) end the run cleanly: every finished frame
// is in the CSV and the summary is marked partial.
int RunTrackerApp(const TrackerAppOptions& options, std::atomic<bool>* stop_request = nullptr);

// Parses "x,y,r;x,y,r" (spaces allowed). Throws std::invalid_argument naming the offending item.
std::vector<Circle> ParseInitCircles(const std::string& text);

}  // namespace sphere
