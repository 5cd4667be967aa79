// Every bad input VideoSource can meet, each with the message it must give. Test videos are
// written with cv::VideoWriter into a fresh temporary folder per test.
#include "sphere/video_source.hpp"

#include <unistd.h>

#include <sys/stat.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

namespace sphere {
namespace {

namespace fs = std::filesystem;
using ReadStatus = VideoSource::ReadStatus;

class VideoSourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("sphere_video_source_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // Readable by others, so the unreadable-file test can run as an unprivileged user.
    fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                              fs::perms::others_read | fs::perms::others_exec);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  // Frame i is uniform gray level 4 * i plus a little fixed noise, so frames differ in
  // content (MJPEG sizes vary) and the level tells which frame was decoded.
  static cv::Mat TestFrame(int i, cv::Size size = cv::Size(160, 120)) {
    cv::Mat frame(size, CV_8UC3, cv::Scalar::all(4 * i));
    cv::Mat noise(size, CV_8UC3);
    cv::RNG rng(1000 + i);  // fixed seed
    rng.fill(noise, cv::RNG::UNIFORM, cv::Scalar::all(0), cv::Scalar::all(8));
    frame += noise;
    return frame;
  }

  std::string WriteVideo(const std::string& name, int frame_count, const char* fourcc = "MJPG",
                         double fps = 240.0) {
    const std::string path = Path(name);
    cv::VideoWriter writer(path, cv::CAP_FFMPEG,
                           cv::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]), fps,
                           cv::Size(160, 120));
    EXPECT_TRUE(writer.isOpened()) << "cannot write " << path;
    for (int i = 0; i < frame_count; ++i) writer.write(TestFrame(i));
    writer.release();
    return path;
  }

  void WriteText(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name)) << text;
  }

  fs::path dir_;
};

// The message of the std::runtime_error that Open(spec) throws; "" if it does not throw.
std::string OpenError(const std::string& spec) {
  try {
    VideoSource::Open(spec);
  } catch (const std::runtime_error& error) {
    return error.what();
  }
  return "";
}

bool Contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

struct ReadRecord {
  ReadStatus status;
  std::int64_t index;
  double time_s;
  std::string message;
  cv::Mat frame;
};

std::vector<ReadRecord> ReadAll(VideoSource* source) {
  std::vector<ReadRecord> records;
  for (int guard = 0; guard < 10000; ++guard) {
    ReadRecord record;
    record.index = -1;
    record.time_s = -1;
    cv::Mat frame;
    record.status = source->Read(&frame, &record.index, &record.time_s, &record.message);
    if (record.status == ReadStatus::kEnd) break;
    record.frame = frame;
    records.push_back(record);
  }
  return records;
}

TEST(VideoSourceEnumTest, ReadStatusSpellingRoundTrips) {
  for (ReadStatus s : {ReadStatus::kFrame, ReadStatus::kEnd, ReadStatus::kDamaged, ReadStatus::kGap,
                       ReadStatus::kSizeChanged}) {
    EXPECT_EQ(ReadStatusFromString(ToString(s)), s);
  }
  EXPECT_EQ(ReadStatusFromString("Frame"), std::nullopt);
}

TEST(VideoSourceOptionsTest, ValidateNamesTheField) {
  VideoSource::Options options;
  options.fallback_fps = 0;
  try {
    options.Validate();
    FAIL() << "fallback_fps = 0 accepted";
  } catch (const std::invalid_argument& error) {
    EXPECT_TRUE(Contains(error.what(), "fallback_fps is 0")) << error.what();
  }
  EXPECT_THROW(VideoSource::Open("x.mp4", options), std::invalid_argument);
}

TEST_F(VideoSourceTest, CleanVideoGivesEveryFrameWithContainerTimestamps) {
  constexpr int kFrames = 30;
  constexpr double kMaxLevelError = 6.0;  // MJPEG is lossy; levels are 4 apart
  const std::string path = WriteVideo("clean.avi", kFrames);
  auto source = VideoSource::Open(path);
  EXPECT_EQ(source->Fps(), 240.0);
  EXPECT_EQ(source->FrameSize(), cv::Size(160, 120));
  EXPECT_EQ(source->FrameCountHint(), kFrames);
  EXPECT_TRUE(Contains(source->Description(), "clean.avi")) << source->Description();
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), static_cast<std::size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    const ReadRecord& r = records[static_cast<std::size_t>(i)];
    ASSERT_EQ(r.status, ReadStatus::kFrame) << r.message;
    EXPECT_EQ(r.index, i);
    EXPECT_NEAR(r.time_s, i / 240.0, 1e-6);
    EXPECT_TRUE(r.message.empty());
    EXPECT_NEAR(cv::mean(r.frame)[0], 4 * i + 3.5, kMaxLevelError) << "frame " << i;
  }
}

TEST_F(VideoSourceTest, EveryWritableCodecReads) {
  // What Debian's OpenCV 4.6 + FFmpeg can write; each must read back whole.
  constexpr int kFrames = 12;
  for (const auto& [name, fourcc] :
       std::vector<std::pair<std::string, const char*>>{{"mjpg.avi", "MJPG"},
                                                        {"ffv1.mkv", "FFV1"},
                                                        {"mp4v.mp4", "mp4v"},
                                                        {"avc1.mp4", "avc1"}}) {
    const std::string path = WriteVideo(name, kFrames, fourcc);
    auto source = VideoSource::Open(path);
    const std::vector<ReadRecord> records = ReadAll(source.get());
    ASSERT_EQ(records.size(), static_cast<std::size_t>(kFrames)) << name;
    for (const ReadRecord& r : records) EXPECT_EQ(r.status, ReadStatus::kFrame) << name;
  }
}

TEST_F(VideoSourceTest, MissingFile) {
  const std::string message = OpenError(Path("nope.mp4"));
  EXPECT_TRUE(Contains(message, "nope.mp4")) << message;
  EXPECT_TRUE(Contains(message, "does not exist")) << message;
}

TEST_F(VideoSourceTest, WildcardIsExplained) {
  const std::string message = OpenError(Path("*.jpg"));
  EXPECT_TRUE(Contains(message, "printf pattern")) << message;
}

TEST_F(VideoSourceTest, FolderInsteadOfVideo) {
  const std::string message = OpenError(dir_.string());
  EXPECT_TRUE(Contains(message, "is a folder")) << message;
  EXPECT_TRUE(Contains(message, "%06d")) << message;
}

TEST_F(VideoSourceTest, UnreadableFile) {
  const std::string path = WriteVideo("locked.avi", 5);
  ASSERT_EQ(::chmod(path.c_str(), 0), 0);
  // Permissions do not bind root, so the check runs in a child that drops to user "nobody".
  EXPECT_EXIT(
      {
        if (::geteuid() == 0 && (::setgid(65534) != 0 || ::setuid(65534) != 0)) std::_Exit(2);
        const std::string message = OpenError(path);
        std::_Exit(Contains(message, "cannot be read") && Contains(message, "locked.avi") ? 0 : 1);
      },
      ::testing::ExitedWithCode(0), "");
}

TEST_F(VideoSourceTest, TextFileNamedMp4) {
  WriteText("notes.mp4", "hello, this is a text file and not a video\n");
  const std::string message = OpenError(Path("notes.mp4"));
  EXPECT_TRUE(Contains(message, "is not a video")) << message;
  EXPECT_TRUE(Contains(message, "starts with \"hello")) << message;
}

TEST_F(VideoSourceTest, ZeroByteFile) {
  WriteText("empty.mp4", "");
  const std::string message = OpenError(Path("empty.mp4"));
  EXPECT_TRUE(Contains(message, "is empty (0 bytes)")) << message;
}

TEST_F(VideoSourceTest, ContainerWithZeroFrames) {
  const std::string path = WriteVideo("zero.avi", 0);
  const std::string message = OpenError(path);
  EXPECT_TRUE(Contains(message, "holds no decodable frame")) << message;
}

TEST_F(VideoSourceTest, TruncatedMp4WithoutIndex) {
  // A recording cut off before its index (moov) was written: nothing is decodable.
  const std::string path = WriteVideo("full.mp4", 30, "mp4v");
  const auto size = fs::file_size(path);
  fs::resize_file(path, size / 2);
  const std::string message = OpenError(path);
  EXPECT_TRUE(Contains(message, "is not a video OpenCV can open")) << message;
  EXPECT_TRUE(Contains(message, "cut off")) << message;
}

TEST_F(VideoSourceTest, TruncatedVideoGivesFramesUpToTheDamageThenReportsIt) {
  constexpr int kFrames = 60;
  constexpr double kMaxLevelError = 6.0;
  const std::string path = WriteVideo("truncated.avi", kFrames);
  fs::resize_file(path, fs::file_size(path) * 6 / 10);
  auto source = VideoSource::Open(path);
  EXPECT_EQ(source->FrameCountHint(), kFrames);
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_GE(records.size(), 2u);
  const std::size_t decoded = records.size() - 1;
  EXPECT_GT(decoded, 10u) << "most of the frames before the cut must decode";
  EXPECT_LT(decoded, static_cast<std::size_t>(kFrames));
  for (std::size_t i = 0; i < decoded; ++i) {
    ASSERT_EQ(records[i].status, ReadStatus::kFrame) << records[i].message;
    EXPECT_EQ(records[i].index, static_cast<std::int64_t>(i));
    EXPECT_NEAR(cv::mean(records[i].frame)[0], 4.0 * static_cast<double>(i) + 3.5, kMaxLevelError);
  }
  const ReadRecord& damage = records.back();
  EXPECT_EQ(damage.status, ReadStatus::kDamaged);
  EXPECT_EQ(damage.index, static_cast<std::int64_t>(decoded));
  EXPECT_TRUE(Contains(damage.message, "frame " + std::to_string(decoded))) << damage.message;
  EXPECT_TRUE(Contains(damage.message, "truncated")) << damage.message;
  EXPECT_TRUE(Contains(damage.message, std::to_string(kFrames - decoded) + " frames are missing"))
      << damage.message;
  std::cout << "damage report: " << damage.message << "\n";
}

// Overwrites a tenth of the file, from `start_fraction` of its length on, with random bytes.
void CorruptStretch(const std::string& path, double start_fraction) {
  const auto size = fs::file_size(path);
  std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
  file.seekp(static_cast<std::streamoff>(static_cast<double>(size) * start_fraction));
  std::mt19937 rng(7);  // fixed seed
  for (std::uintmax_t i = 0; i < size / 10; ++i) file.put(static_cast<char>(rng() & 0xff));
}

TEST_F(VideoSourceTest, CorruptedMiddleIsReportedWithItsIndicesAndReadingGoesOn) {
  // Matroska time-stamps every frame, so frames skipped by the decoder show as a jump: they are
  // reported with their indices, and the frames after them keep their true indices.
  constexpr int kFrames = 60;
  const std::string path = WriteVideo("corrupt.mkv", kFrames, "FFV1");
  CorruptStretch(path, 0.45);
  auto source = VideoSource::Open(path);
  const std::vector<ReadRecord> records = ReadAll(source.get());
  int frames = 0;
  int damage_reports = 0;
  int frames_after_damage = 0;
  std::int64_t previous_index = -1;
  for (const ReadRecord& r : records) {
    EXPECT_GT(r.index, previous_index) << "indices must increase";
    previous_index = r.index;
    if (r.status == ReadStatus::kDamaged) {
      ++damage_reports;
      EXPECT_TRUE(Contains(r.message, "frames " + std::to_string(r.index) + "..")) << r.message;
      std::cout << "damage report: " << r.message << "\n";
      continue;
    }
    ASSERT_EQ(r.status, ReadStatus::kFrame);
    ++frames;
    if (damage_reports > 0) ++frames_after_damage;
    // FFV1 is lossless: the content proves the index is the frame's true one. The frame in
    // which the garbage starts decodes partly (FFmpeg does not flag it), so that one must only
    // be mostly right.
    const cv::Mat expected = TestFrame(static_cast<int>(r.index));
    cv::Mat equal;
    cv::compare(r.frame.reshape(1), expected.reshape(1), equal, cv::CMP_EQ);
    const double equal_share = cv::countNonZero(equal) / static_cast<double>(equal.total());
    const bool next_is_damage = &r != &records.back() && (&r + 1)->status == ReadStatus::kDamaged;
    constexpr double kMinEqualShareAtDamage = 0.5;
    EXPECT_GE(equal_share, next_is_damage ? kMinEqualShareAtDamage : 1.0)
        << "frame delivered as " << r.index << " is another frame";
    EXPECT_NEAR(r.time_s, static_cast<double>(r.index) / 240.0, 0.5 / 240.0);
  }
  EXPECT_EQ(damage_reports, 1);
  EXPECT_LT(frames, kFrames);
  EXPECT_GT(frames_after_damage, 0) << "reading must go on after the damage";
}

TEST_F(VideoSourceTest, CorruptedMiddleOfAnAviIsReportedAtTheEnd) {
  // AVI does not time-stamp frames: FFmpeg renumbers what follows the damage, so the shortfall
  // can only be reported once the stream ends, against the frame count of the header.
  constexpr int kFrames = 60;
  const std::string path = WriteVideo("corrupt.avi", kFrames);
  CorruptStretch(path, 0.45);
  auto source = VideoSource::Open(path);
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_FALSE(records.empty());
  const ReadRecord& last = records.back();
  EXPECT_EQ(last.status, ReadStatus::kDamaged);
  EXPECT_EQ(last.index, static_cast<std::int64_t>(records.size() - 1));
  EXPECT_TRUE(Contains(last.message, "announces 60 frames")) << last.message;
  EXPECT_TRUE(Contains(last.message, std::to_string(kFrames - last.index) + " frames are missing"))
      << last.message;
}

TEST_F(VideoSourceTest, CameraThatDoesNotExist) {
  const std::string message = OpenError("57");
  EXPECT_TRUE(Contains(message, "camera 57 could not be opened")) << message;
}

// ---- image sequences ----

class ImageSequenceTest : public VideoSourceTest {
 protected:
  void WriteImage(int number, const cv::Mat& image, const std::string& ext = ".png") {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d", number);
    ASSERT_TRUE(cv::imwrite(Path(std::string(name) + ext), image));
  }
  std::string Pattern(const std::string& ext = ".png") const { return Path("%06d" + ext); }
};

TEST_F(ImageSequenceTest, MissingFrameIsAGapAndReadingGoesOn) {
  for (int i = 0; i < 8; ++i) {
    if (i != 4) WriteImage(i, TestFrame(i));
  }
  auto source = VideoSource::Open(Pattern());
  EXPECT_EQ(source->FrameCountHint(), 8);
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 8u);
  for (int i = 0; i < 8; ++i) {
    const ReadRecord& r = records[static_cast<std::size_t>(i)];
    EXPECT_EQ(r.index, i);
    EXPECT_NEAR(r.time_s, i / 240.0, 1e-12);
    if (i == 4) {
      EXPECT_EQ(r.status, ReadStatus::kGap);
      EXPECT_TRUE(Contains(r.message, "000004.png")) << r.message;
      EXPECT_TRUE(Contains(r.message, "(frame 4)")) << r.message;
      EXPECT_TRUE(Contains(r.message, "continues with frame 5")) << r.message;
    } else {
      ASSERT_EQ(r.status, ReadStatus::kFrame) << r.message;
      // PNG is lossless: the very pixels come back.
      EXPECT_EQ(cv::norm(r.frame, TestFrame(i), cv::NORM_INF), 0.0);
    }
  }
}

TEST_F(ImageSequenceTest, SeveralMissingFramesAreOneGap) {
  for (int i : {0, 1, 5, 6}) WriteImage(i, TestFrame(i));
  auto source = VideoSource::Open(Pattern());
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 5u);
  EXPECT_EQ(records[2].status, ReadStatus::kGap);
  EXPECT_EQ(records[2].index, 2);
  EXPECT_TRUE(Contains(records[2].message, "frames 2..4")) << records[2].message;
  EXPECT_EQ(records[3].index, 5);
  EXPECT_EQ(records[4].index, 6);
}

TEST_F(ImageSequenceTest, NumberingStartsAtTheFirstFile) {
  for (int i = 1; i <= 3; ++i) WriteImage(i, TestFrame(i));
  auto source = VideoSource::Open(Pattern());
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 3u);
  EXPECT_EQ(records[0].index, 0);
  EXPECT_EQ(cv::norm(records[0].frame, TestFrame(1), cv::NORM_INF), 0.0);
}

TEST_F(ImageSequenceTest, ResolutionChangeMidStream) {
  for (int i = 0; i < 6; ++i) {
    WriteImage(i, TestFrame(i, i < 3 ? cv::Size(160, 120) : cv::Size(80, 60)));
  }
  auto source = VideoSource::Open(Pattern());
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 6u);
  EXPECT_EQ(records[2].status, ReadStatus::kFrame);
  EXPECT_EQ(records[3].status, ReadStatus::kSizeChanged);
  EXPECT_EQ(records[3].index, 3);
  EXPECT_EQ(records[3].frame.size(), cv::Size(80, 60));
  EXPECT_TRUE(Contains(records[3].message, "(frame 3) is 80x60")) << records[3].message;
  EXPECT_TRUE(Contains(records[3].message, "160x120")) << records[3].message;
  EXPECT_EQ(records[4].status, ReadStatus::kFrame);
  EXPECT_EQ(source->FrameSize(), cv::Size(80, 60));
}

TEST_F(ImageSequenceTest, GraySixteenBitAndFourChannelComeBackAsStored) {
  cv::Mat gray(48, 64, CV_8UC1);
  cv::Mat deep(48, 64, CV_16UC3);
  cv::Mat bgra(48, 64, CV_8UC4);
  cv::RNG rng(3);  // fixed seed
  rng.fill(gray, cv::RNG::UNIFORM, 0, 256);
  rng.fill(deep, cv::RNG::UNIFORM, 0, 65536);
  rng.fill(bgra, cv::RNG::UNIFORM, 0, 256);
  WriteImage(0, gray);
  WriteImage(1, deep);
  WriteImage(2, bgra);
  auto source = VideoSource::Open(Pattern());
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 3u);
  const cv::Mat* expected[] = {&gray, &deep, &bgra};
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(records[i].status, ReadStatus::kFrame) << records[i].message;
    EXPECT_EQ(records[i].frame.type(), expected[i]->type()) << "frame " << i;
    EXPECT_EQ(cv::norm(records[i].frame, *expected[i], cv::NORM_INF), 0.0) << "frame " << i;
  }
}

TEST_F(ImageSequenceTest, UndecodableImageIsDamageAndReadingGoesOn) {
  WriteImage(0, TestFrame(0));
  WriteText("000001.png", "not a png at all");
  WriteImage(2, TestFrame(2));
  auto source = VideoSource::Open(Pattern());
  const std::vector<ReadRecord> records = ReadAll(source.get());
  ASSERT_EQ(records.size(), 3u);
  EXPECT_EQ(records[1].status, ReadStatus::kDamaged);
  EXPECT_EQ(records[1].index, 1);
  EXPECT_TRUE(Contains(records[1].message, "000001.png' (frame 1) cannot be decoded"))
      << records[1].message;
  EXPECT_EQ(records[2].status, ReadStatus::kFrame);
}

TEST_F(ImageSequenceTest, PatternMatchingNothing) {
  WriteImage(0, TestFrame(0), ".jpg");
  const std::string message = OpenError(Pattern(".png"));
  EXPECT_TRUE(Contains(message, "matches no file")) << message;
  EXPECT_TRUE(Contains(message, "000000.png")) << message;
}

TEST_F(ImageSequenceTest, PatternDigitCountMustMatch) {
  WriteImage(0, TestFrame(0));  // 000000.png does not match %04d
  const std::string message = OpenError(Path("%04d.png"));
  EXPECT_TRUE(Contains(message, "matches no file")) << message;
}

TEST_F(ImageSequenceTest, PatternFolderMissing) {
  const std::string message = OpenError(Path("absent/%06d.png"));
  EXPECT_TRUE(Contains(message, "does not exist")) << message;
  EXPECT_TRUE(Contains(message, "absent")) << message;
}

TEST_F(ImageSequenceTest, PatternWithoutIntegerConversion) {
  const std::string message = OpenError(Path("%s.png"));
  EXPECT_TRUE(Contains(message, "no integer conversion")) << message;
}

TEST_F(ImageSequenceTest, UndecodableFirstImage) {
  WriteText("000000.png", "garbage");
  WriteImage(1, TestFrame(1));
  const std::string message = OpenError(Pattern());
  EXPECT_TRUE(Contains(message, "000000.png")) << message;
  EXPECT_TRUE(Contains(message, "cannot be decoded")) << message;
}

TEST(VideoSourceRealTest, ReadsTheRealSequence) {
  const fs::path folder = fs::path(SPHERE_REAL_DATA_DIR) / "av1" / "frames";
  if (!fs::is_directory(folder)) GTEST_SKIP() << "no real footage at " << folder;
  auto source = VideoSource::Open((folder / "%06d.jpg").string());
  EXPECT_EQ(source->FrameSize(), cv::Size(640, 480));
  const std::vector<ReadRecord> records = ReadAll(source.get());
  EXPECT_EQ(static_cast<std::int64_t>(records.size()), source->FrameCountHint());
  for (const ReadRecord& r : records) EXPECT_EQ(r.status, ReadStatus::kFrame) << r.message;
}

}  // namespace
}  // namespace sphere
