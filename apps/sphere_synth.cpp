// sphere_synth: renders a synthetic marker sequence (video + ground truth CSV) from a preset.
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/version.hpp"

namespace {

std::string JoinPresetNames() {
  std::string names;
  for (const std::string& name : sphere::synth::PresetNames()) {
    names += (names.empty() ? "" : ", ") + name;
  }
  return names;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Renders a synthetic 240 fps sphere-marker clip with exact ground truth.",
               "sphere_synth"};
  app.set_version_flag("--version", std::string("sphere_synth ") + sphere::kVersion);
  std::string preset = "athlete";
  int frames = 960;
  std::uint64_t seed = 1;
  std::string out_dir = ".";
  std::string format = "mp4";
  bool list = false;
  double gain = 0.0;
  int png_frame = -1;
  std::string name;
  app.add_option("--preset", preset, "scenario: " + JoinPresetNames());
  app.add_option("--frames", frames, "number of frames (>= 1)");
  app.add_option("--seed", seed, "random seed (same seed, same clip)");
  app.add_option("-o,--output", out_dir, "output folder (created when missing)");
  app.add_option("--format", format, "video format: mp4 (H.264) or mkv (lossless FFV1)");
  app.add_option("--name", name, "file stem (default: the preset name)");
  app.add_flag("--list", list, "print the preset names and exit");
  app.add_option("--gain", gain, "global brightness gain 0.05..4 (default: the preset's)");
  app.add_option("--png-frame", png_frame,
                 "also write frame N as DIR/STEM_frameN.png, with its ground truth on stdout");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (list) {
    for (const std::string& preset_name : sphere::synth::PresetNames())
      std::cout << preset_name << '\n';
    return 0;
  }
  if (format != "mp4" && format != "mkv") {
    std::cerr << "sphere_synth: --format is \"" << format << "\"; use mp4 or mkv\n";
    return 2;
  }
  if (frames < 1) {
    std::cerr << "sphere_synth: --frames is " << frames << "; it must be >= 1\n";
    return 2;
  }
  if (png_frame >= frames) {
    std::cerr << "sphere_synth: --png-frame is " << png_frame << "; the clip has " << frames
              << " frames\n";
    return 2;
  }
  try {
    sphere::synth::SceneOptions options = sphere::synth::PresetOptions(preset, frames, seed);
    if (app.count("--gain") > 0) {
      options.gain = gain;
      options.gain_end.reset();
    }
    const sphere::synth::SceneRenderer renderer(options);
    std::filesystem::create_directories(out_dir);
    const std::string stem =
        (std::filesystem::path(out_dir) / (name.empty() ? preset : name)).string();
    if (png_frame >= 0) {
      cv::Mat frame;
      std::vector<sphere::GroundTruthRow> truth;
      renderer.Render(png_frame, &frame, &truth);
      const std::string png = stem + "_frame" + std::to_string(png_frame) + ".png";
      if (!cv::imwrite(png, frame)) throw std::runtime_error("cannot write " + png);
      std::cout << "wrote " << png << "\nframe,id,cx,cy,r,visible\n";
      for (const sphere::GroundTruthRow& row : truth) {
        std::cout << row.frame << ',' << row.id << ',' << row.circle.cx << ',' << row.circle.cy
                  << ',' << row.circle.r << ',' << row.visible << '\n';
      }
    }
    const std::string video = stem + "." + format;
    const std::string csv = stem + "_gt.csv";
    sphere::synth::WriteClip(renderer, video, csv);
    std::cout << "wrote " << video << " and " << csv << " (" << frames << " frames, "
              << renderer.FrameSize().width << "x" << renderer.FrameSize().height << " at "
              << renderer.Fps() << " fps)\n";
  } catch (const std::invalid_argument& e) {
    std::cerr << "sphere_synth: " << e.what() << '\n';
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "sphere_synth: " << e.what() << '\n';
    return 1;
  }
  return 0;
}
