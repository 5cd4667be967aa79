// End to end: the sphere_eval app on files written by the project's own CSV writers.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "sphere/trajectory_io.hpp"

namespace sphere {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitBadInput = 2;

class SphereEvalAppTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("sphere_eval_app_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
    std::vector<GroundTruthRow> truth;
    std::vector<TrajectoryRow> output;
    for (int frame = 0; frame < 30; ++frame) {
      truth.push_back({frame, 0, {50.0 + frame, 40.0, 10.0}, 1.0});
      output.push_back(
          {frame, frame / 240.0, 0, {50.3 + frame, 40.0, 10.0}, MarkerStatus::kMeasured, 0.9});
    }
    WriteGroundTruthCsv(Path("gt.csv"), truth);
    WriteTrajectoryCsv(Path("pred.csv"), output);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  // Runs the app with `arguments`; returns its exit status, stdout+stderr in `text`.
  int Run(const std::string& arguments, std::string* text) const {
    const std::string log = Path("log.txt");
    const std::string command =
        std::string(SPHERE_EVAL_APP) + " " + arguments + " >" + log + " 2>&1";
    const int status = std::system(command.c_str());
    std::ifstream in(log);
    text->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  std::filesystem::path dir_;
};

TEST_F(SphereEvalAppTest, PrintsTableAndWritesJsonAndPlots) {
  std::string text;
  ASSERT_EQ(
      Run(Path("gt.csv") + " " + Path("pred.csv") + " " + Path("gt.csv") + " " + Path("pred.csv") +
              " --names ours,again --json " + Path("m.json") + " --plots " + Path("plots"),
          &text),
      kExitOk)
      << text;
  EXPECT_NE(text.find("P@1px"), std::string::npos) << text;
  EXPECT_NE(text.find("again"), std::string::npos) << text;
  EXPECT_NE(text.find("precision@1/2/5 px 1.000 / 1.000 / 1.000"), std::string::npos) << text;
  EXPECT_TRUE(std::filesystem::file_size(Path("m.json")) > 0);
  EXPECT_TRUE(std::filesystem::exists(Path("plots/precision.png")));
  EXPECT_TRUE(std::filesystem::exists(Path("plots/success.png")));
}

TEST_F(SphereEvalAppTest, BadInputExitsWithTwoAndSaysWhy) {
  std::string text;
  EXPECT_EQ(Run(Path("gt.csv"), &text), kExitBadInput);
  EXPECT_NE(text.find("pairs"), std::string::npos) << text;

  EXPECT_EQ(Run(Path("gt.csv") + " " + Path("absent.csv"), &text), kExitBadInput);
  EXPECT_NE(text.find("absent.csv"), std::string::npos) << text;

  std::ofstream(Path("bad.csv")) << "frame,id,cx,cy,r,visible\n0,0,1,2,-3,1\n";
  EXPECT_EQ(Run(Path("bad.csv") + " " + Path("pred.csv"), &text), kExitBadInput);
  EXPECT_NE(text.find("bad.csv:2:9: negative r"), std::string::npos) << text;

  EXPECT_EQ(Run(Path("gt.csv") + " " + Path("pred.csv") + " --names a,b", &text), kExitBadInput);
  EXPECT_EQ(Run(Path("gt.csv") + " " + Path("pred.csv") + " --min-visible 0", &text),
            kExitBadInput);
  EXPECT_NE(text.find("min_visible"), std::string::npos) << text;
  EXPECT_EQ(Run("--no-such-option", &text), kExitBadInput);
}

}  // namespace
}  // namespace sphere
