// sphere_tracker: finds and follows sphere markers in a recorded video, an image sequence or a
// camera, and writes one CSV row per marker per frame as frames finish.
//
// Threads: the main thread decodes (VideoSource) and pushes into the StreamingTracker's queue
// (blocking policy, so a file run is deterministic); the tracking thread runs the engine,
// writes the CSV and the overlay. SIGINT/SIGTERM stop the decoder; what is queued is still
// tracked and written, and the summary says the run is partial.
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "sphere/engine.hpp"
#include "sphere/engine_config.hpp"
#include "sphere/streaming_tracker.hpp"
#include "sphere/tracker_app.hpp"
#include "sphere/trajectory_io.hpp"
#include "sphere/version.hpp"
#include "sphere/video_source.hpp"

int main(int argc, char** argv) {
  sphere::TrackerAppOptions options;
  CLI::App app{"Finds and follows sphere markers in a recorded video.", "sphere_tracker"};
  app.set_version_flag("--version", std::string("sphere_tracker ") + sphere::kVersion);
  app.add_option("INPUT", options.input,
                 "video file, image-sequence pattern (frames/%06d.jpg) or camera index")
      ->required();
  app.add_option("--config", options.config_path, "engine config (YAML or JSON)");
  auto* init = app.add_option("--init", options.init_circles, "initial circles \"x,y,r;x,y,r\"");
  auto* init_file =
      app.add_option("--init-file", options.init_file, "ground truth CSV: its first frame's rows");
  auto* markers = app.add_option("--markers", options.markers, "markers to acquire automatically")
                      ->check(CLI::Range(1, 64));
  init->excludes(init_file)->excludes(markers);
  init_file->excludes(markers);
  app.add_option("--fps", options.fps,
                 "frame rate of an image sequence (or a video that gives none); default 240")
      ->check(CLI::Range(0.001, 100000.0));
  app.add_option("--out", options.out_csv, "trajectory CSV (default: next to the input)");
  app.add_option("--summary", options.summary_json, "summary JSON");
  app.add_option("--overlay", options.overlay_video, "overlay video (circles, ids, trails)");
  app.add_flag("--smooth", options.smooth, "offline RTS smoothing of the whole trajectory");
  app.add_flag("--quiet", options.quiet, "no progress bar or summary on stderr");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : sphere::kExitBadInput;
  }
  return sphere::RunTrackerApp(options);
}
