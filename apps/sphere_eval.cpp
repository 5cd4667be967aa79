// sphere_eval: scores trajectories against ground truth, the same way for every tracker.
//   sphere_eval GT.csv PRED.csv [GT2.csv PRED2.csv ...] [--json out.json] [--plots DIR]
//               [--names a,b] [--markdown]
// Prints a table (and a brief report per run), writes JSON and the OTB precision and success
// plots. Exit status: 0 on success, 2 on bad input (arguments, unreadable or malformed files).
#include <filesystem>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "sphere/metrics.hpp"
#include "sphere/tracking_plots.hpp"
#include "sphere/trajectory_io.hpp"
#include "sphere/version.hpp"

namespace {

constexpr int kExitBadInput = 2;

std::vector<std::string> SplitNames(const std::string& text) {
  std::vector<std::string> names;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    names.push_back(text.substr(start, comma == std::string::npos ? comma : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return names;
}

int Run(const std::vector<std::string>& files, const std::string& json_path,
        const std::string& plots_dir, const std::string& names_text, bool markdown,
        const sphere::EvaluationOptions& options) {
  if (files.size() % 2 != 0) {
    std::cerr << "sphere_eval: got " << files.size()
              << " files; expected pairs of GT.csv PRED.csv\n";
    return kExitBadInput;
  }
  std::vector<std::string> names;
  if (!names_text.empty()) {
    names = SplitNames(names_text);
    if (names.size() != files.size() / 2) {
      std::cerr << "sphere_eval: --names has " << names.size() << " names for " << files.size() / 2
                << " GT/PRED pairs\n";
      return kExitBadInput;
    }
  }
  try {
    options.Validate();
  } catch (const std::invalid_argument& error) {
    std::cerr << "sphere_eval: " << error.what() << "\n";
    return kExitBadInput;
  }

  std::vector<sphere::SequenceMetrics> runs;
  for (std::size_t pair = 0; pair < files.size() / 2; ++pair) {
    const std::string& truth_path = files[2 * pair];
    const std::string& output_path = files[2 * pair + 1];
    try {
      const auto truth = sphere::ReadGroundTruthCsv(truth_path);
      const auto output = sphere::ReadTrajectoryCsv(output_path);
      runs.push_back(sphere::Evaluate(truth, output, options));
    } catch (const std::runtime_error& error) {  // CsvError included: it names FILE:LINE:COL
      std::cerr << "sphere_eval: " << error.what() << "\n";
      return kExitBadInput;
    }
    runs.back().name =
        names.empty() ? std::filesystem::path(output_path).stem().string() : names[pair];
  }

  std::cout << (markdown ? sphere::FormatMarkdownTable(runs) : sphere::FormatTable(runs));
  if (!markdown) {
    for (const auto& run : runs) std::cout << "\n" << run.BriefReport();
  }

  // Output files are not "bad input": a failure to write them is an ordinary error (exit 1).
  if (!json_path.empty()) {
    std::ofstream out(json_path, std::ios::binary | std::ios::trunc);
    out << sphere::ToJson(runs);
    out.flush();
    if (!out) {
      std::cerr << "sphere_eval: " << json_path << ": cannot write JSON\n";
      return 1;
    }
  }
  if (!plots_dir.empty()) {
    try {
      std::filesystem::create_directories(plots_dir);
      sphere::WritePng((std::filesystem::path(plots_dir) / "precision.png").string(),
                       sphere::DrawPrecisionPlot(runs));
      sphere::WritePng((std::filesystem::path(plots_dir) / "success.png").string(),
                       sphere::DrawSuccessPlot(runs));
    } catch (const std::exception& error) {
      std::cerr << "sphere_eval: " << error.what() << "\n";
      return 1;
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Scores trajectories against ground truth: precision@1/2/5 px, lost share, failure "
      "events, centre and radius error, success AUC, ghosts and identity switches.",
      "sphere_eval"};
  app.set_version_flag("--version", std::string("sphere_eval ") + sphere::kVersion);
  std::vector<std::string> files;
  std::string json_path, plots_dir, names;
  bool markdown = false;
  sphere::EvaluationOptions options;
  app.add_option("FILES", files, "GT.csv PRED.csv pairs (ground truth, then trajectory)")
      ->required();
  app.add_option("--json", json_path, "write every figure and curve as JSON to this file");
  app.add_option("--plots", plots_dir, "write precision.png and success.png into this folder");
  app.add_option("--names", names, "comma-separated run names (default: PRED file stems)");
  app.add_flag("--markdown", markdown, "print the table as GitHub Markdown");
  app.add_option("--min-visible", options.min_visible,
                 "share of a marker in view for a frame to be scored, (0, 1]")
      ->capture_default_str();
  app.add_option("--ghost-visible", options.ghost_visible,
                 "share in view below which a measured output is a ghost, [0, min-visible]")
      ->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    return app.exit(error) == 0 ? 0 : kExitBadInput;
  }
  return Run(files, json_path, plots_dir, names, markdown, options);
}
