// sphere_calibrate: learns a tracker config from a few annotated frames of a lab's own footage.
//   sphere_calibrate VIDEO ANNOTATIONS.csv -o config.yaml [--fit-share 0.7] [--seed N]
//                    [--report report.json] [--start start.yaml] [--apply-noise]
// Learns the HSV signature, the Hough and detection parameters and the Kalman noise
// (calibration.hpp), prints a brief report (check-set figures) and writes a config that
// `sphere_tracker --config` reads. Exit status: 0 on success, 2 on bad input (arguments,
// unreadable or malformed files, labels outside the video), 1 when an output cannot be written.
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>

#include <CLI/CLI.hpp>

#include "sphere/calibration.hpp"
#include "sphere/engine_config.hpp"
#include "sphere/trajectory_io.hpp"
#include "sphere/version.hpp"

namespace {

constexpr int kExitBadInput = 2;

int Run(const std::string& video, const std::string& annotations, const std::string& output,
        const std::string& report_path, const std::string& start_path,
        sphere::CalibrationOptions options) {
  sphere::Engine::Options start;
  std::vector<sphere::LabelledFrame> labelled;
  std::unique_ptr<sphere::VideoSource> clip;
  try {
    options.Validate();
    if (!start_path.empty()) start = sphere::LoadEngineConfig(start_path);
    labelled = sphere::LoadLabelledFrames(video, annotations);
    clip = sphere::VideoSource::Open(video);
  } catch (const std::exception& error) {  // CsvError (FILE:LINE:COL), ConfigError, input errors
    std::cerr << "sphere_calibrate: " << error.what() << "\n";
    return kExitBadInput;
  }
  sphere::CalibrationResult result;
  try {
    result = sphere::Calibrate(start, labelled, sphere::ClipFrames(clip.get()), options);
  } catch (const sphere::CalibrationInputError& error) {
    std::cerr << "sphere_calibrate: " << error.what() << "\n";
    return kExitBadInput;
  }
  std::cout << result.summary.BriefReport();
  try {
    sphere::SaveEngineConfig(output, result.options);
  } catch (const std::exception& error) {
    std::cerr << "sphere_calibrate: " << error.what() << "\n";
    return 1;
  }
  if (!report_path.empty()) {
    std::ofstream out(report_path, std::ios::binary | std::ios::trunc);
    out << result.summary.ToJson() << "\n";
    out.flush();
    if (!out) {
      std::cerr << "sphere_calibrate: " << report_path << ": cannot write the report\n";
      return 1;
    }
  }
  std::cout << "wrote " << output << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Learns the marker signature, the Hough and detection parameters and the Kalman noise from "
      "annotated frames, and writes a config for sphere_tracker --config.",
      "sphere_calibrate"};
  app.set_version_flag("--version", std::string("sphere_calibrate ") + sphere::kVersion);
  std::string video, annotations, output, report_path, start_path;
  sphere::CalibrationOptions options;
  app.add_option("VIDEO", video, "video file or image-sequence pattern (frames/%06d.jpg)")
      ->required();
  app.add_option("ANNOTATIONS", annotations, "CSV frame,id,cx,cy,r[,visible]; >= 3 frames")
      ->required();
  app.add_option("-o,--output", output, "config file to write (.yaml, .yml or .json)")->required();
  app.add_option("--fit-share", options.fit_share,
                 "share of annotated frames used for fitting, the rest checks, (0, 1)")
      ->capture_default_str();
  app.add_option("--seed", options.seed, "seed of the fit/check split and the pixel sampling")
      ->capture_default_str();
  app.add_flag("--apply-noise", options.apply_noise,
               "write the fitted Kalman noise into the config (default: report it only)");
  app.add_option("--report", report_path, "write the calibration summary as JSON to this file");
  app.add_option("--start", start_path, "config to start from (default: built-in defaults)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    return app.exit(error) == 0 ? 0 : kExitBadInput;
  }
  return Run(video, annotations, output, report_path, start_path, options);
}
