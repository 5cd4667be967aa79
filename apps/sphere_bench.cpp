// sphere_bench: our engine against OpenCV's KCF, CSRT, MedianFlow, Boosting, MOSSE and MIL and a
// per-frame Hough baseline on the synthetic presets, plus the brightness study, in one process
// on one thread (see comparison_suite.hpp for the protocol).
//   sphere_bench [--out DIR] [--frames N] [--presets a,b] [--peers kcf,csrt] [--repeats N]
//                [--gains 0.15,0.4] [--brightness-frames N] [--no-brightness] [--no-hough]
//                [--lossless] [--seed S]
// Prints the table and writes results.md, results.json and PNG plots into DIR.
// Exit status: 0 on success, 2 on bad arguments, 1 when a run fails.
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "sphere/comparison_suite.hpp"
#include "sphere/peer_trackers.hpp"

namespace {

constexpr int kExitBadInput = 2;
constexpr int kExitRunFailed = 1;

std::string JoinArguments(int argc, char** argv) {
  std::string line = "sphere_bench";
  for (int i = 1; i < argc; ++i) line += std::string(" ") + argv[i];
  return line;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Compare the sphere engine with OpenCV trackers and a per-frame Hough baseline"};
  sphere::ComparisonOptions options;
  std::string out_dir = "data/results";
  std::vector<std::string> peer_names;
  bool no_brightness = false, no_hough = false, lossless = false, no_engine = false;
  app.add_option("--out", out_dir, "folder for results.md, results.json and the PNG plots");
  app.add_option("--frames", options.frames, "frames per scenario")->capture_default_str();
  app.add_option("--presets", options.presets, "synthetic presets to run")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--peers", peer_names, "OpenCV trackers (default: all six)")->delimiter(',');
  app.add_option("--repeats", options.peer_repeats, "runs of each OpenCV tracker per clip")
      ->capture_default_str();
  std::vector<std::string> brightness_peer_names;
  app.add_option("--brightness-peers", brightness_peer_names,
                 "OpenCV trackers of the brightness study (default: all but mil)")
      ->delimiter(',');
  std::vector<std::string> repeated_names;
  app.add_option("--repeat-peers", repeated_names,
                 "OpenCV trackers run --repeats times (default: kcf; 'all' or 'none')")
      ->delimiter(',');
  app.add_option("--engine-repeats", options.engine_repeats, "runs of our engine per clip")
      ->capture_default_str();
  app.add_option("--gains", options.brightness_gains, "brightness study gains")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--brightness-frames", options.brightness_frames, "frames per gain")
      ->capture_default_str();
  app.add_option("--brightness-preset", options.brightness_preset, "preset of the gain sweep")
      ->capture_default_str();
  app.add_option("--jobs", options.jobs, "clips run concurrently (each tracker on one thread)")
      ->capture_default_str();
  app.add_option("--seed", options.seed, "renderer seed")->capture_default_str();
  app.add_flag("--no-brightness", no_brightness, "skip the brightness study");
  app.add_flag("--no-hough", no_hough, "skip the per-frame Hough baseline");
  app.add_flag("--no-engine", no_engine, "skip our engine");
  app.add_flag("--lossless", lossless, "skip the H.264 round trip");
  bool quiet = false;
  app.add_flag("--quiet", quiet, "no progress lines on stderr");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    return app.exit(error) == 0 ? 0 : kExitBadInput;
  }
  if (app.count("--peers") > 0) {
    options.peers.clear();
    for (const std::string& name : peer_names) {
      if (name == "none") continue;
      const std::optional<sphere::PeerKind> kind = sphere::PeerKindFromString(name);
      if (!kind) {
        std::cerr << "sphere_bench: unknown peer \"" << name
                  << "\"; valid: kcf, csrt, medianflow, boosting, mosse, mil, none\n";
        return kExitBadInput;
      }
      options.peers.push_back(*kind);
    }
  }
  if (app.count("--brightness-peers") > 0) {
    options.brightness_peers.clear();
    for (const std::string& name : brightness_peer_names) {
      if (name == "none") continue;
      const std::optional<sphere::PeerKind> kind = sphere::PeerKindFromString(name);
      if (!kind) {
        std::cerr << "sphere_bench: unknown peer \"" << name << "\" in --brightness-peers\n";
        return kExitBadInput;
      }
      options.brightness_peers.push_back(*kind);
    }
  }
  if (app.count("--repeat-peers") > 0) {
    options.repeated_peers.clear();
    for (const std::string& name : repeated_names) {
      if (name == "none") continue;
      if (name == "all") {
        options.repeated_peers = sphere::AllPeerKinds();
        continue;
      }
      const std::optional<sphere::PeerKind> kind = sphere::PeerKindFromString(name);
      if (!kind) {
        std::cerr << "sphere_bench: unknown peer \"" << name << "\" in --repeat-peers\n";
        return kExitBadInput;
      }
      options.repeated_peers.push_back(*kind);
    }
  }
  options.brightness_study = !no_brightness;
  options.hough_baseline = !no_hough;
  options.engine = !no_engine;
  options.through_h264 = !lossless;
  try {
    options.Validate();
  } catch (const std::invalid_argument& error) {
    std::cerr << "sphere_bench: " << error.what() << "\n";
    return kExitBadInput;
  }
  try {
    const sphere::ComparisonReport report = sphere::RunComparison(
        options, quiet ? sphere::ProgressSink{} : sphere::ProgressSink([](const std::string& line) {
          std::cerr << line << std::endl;
        }));
    std::cout << sphere::FormatComparisonText(report);
    const std::vector<std::string> written =
        sphere::WriteComparisonOutputs(report, out_dir, JoinArguments(argc, argv));
    std::cout << "wrote " << written.size() << " files into " << out_dir << " in "
              << static_cast<int>(report.elapsed_s) << " s (" << report.machine << ")\n";
  } catch (const std::exception& error) {
    std::cerr << "sphere_bench: " << error.what() << "\n";
    return kExitRunFailed;
  }
  return 0;
}
