// OpenCV's single-object trackers, run the way the thesis compared with them and scored exactly
// like our engine: KCF (Henriques et al. 2015), CSRT (Lukezic et al. 2017), MedianFlow (Kalal et
// al. 2010), Boosting (Grabner et al. 2006), MOSSE (Bolme et al. 2010) and MIL (Babenko et al.
// 2009), all from the OpenCV build the project links.
//
// Each is initialised from a ground-truth circle as in OTB's one-pass evaluation (Wu et al.
// 2013): the box is the square of side 2r centred on the circle, one tracker instance per marker.
// Boxes follow the project's pixel convention: a box (x, y, w, h) covers the pixel centres
// x .. x + w - 1, so its centre is (x + w / 2 - 0.5, y + h / 2 - 0.5).
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/types.hpp"

namespace sphere {

enum class PeerKind { kKcf, kCsrt, kMedianFlow, kBoosting, kMosse, kMil };

// "kcf", "csrt", "medianflow", "boosting", "mosse", "mil": the spelling of the CLI and tables.
const char* ToString(PeerKind kind);
// Inverse of ToString; std::nullopt for any other spelling.
std::optional<PeerKind> PeerKindFromString(std::string_view text);
// Every kind, in the order of the enum.
std::vector<PeerKind> AllPeerKinds();

// Follows one marker with one OpenCV tracker. Not copyable; one thread at a time.
class PeerTracker {
 public:
  // A fresh, uninitialised tracker of `kind`; the caller owns it.
  static std::unique_ptr<PeerTracker> Create(PeerKind kind);
  ~PeerTracker();
  PeerTracker(const PeerTracker&) = delete;
  PeerTracker& operator=(const PeerTracker&) = delete;

  // (Re)initialises on `frame` (8-bit BGR or gray) around `circle`. Returns false when OpenCV
  // refuses (box off the frame, degenerate radius); Update then returns std::nullopt.
  bool Init(const cv::Mat& frame, const Circle& circle);
  // The circle in the box OpenCV reports (centre of the box, r = (w + h) / 4), or std::nullopt
  // when OpenCV reports failure or the tracker is not initialised.
  std::optional<Circle> Update(const cv::Mat& frame);

  PeerKind kind() const { return kind_; }

 private:
  struct Impl;
  explicit PeerTracker(PeerKind kind);

  PeerKind kind_;
  std::unique_ptr<Impl> impl_;
};

// Fills `bgr` with frame `frame_index` (0, 1, 2, ... in order) and returns true, or returns false
// at the end of the sequence.
using FrameSource = std::function<bool(int frame_index, cv::Mat* bgr)>;

// Frames of a video file or an image sequence (a printf pattern such as "frames/%06d.jpg"),
// read in order through cv::VideoCapture. Throws std::runtime_error naming the path when it
// cannot be opened.
FrameSource OpenVideoFrameSource(const std::string& path);

// Runs one peer per marker over `frames` and returns rows in our trajectory format, so they are
// scored exactly like ours. Each marker of `initial_truth` (normally the frame-0 rows; the
// earliest row per id is used) is initialised on its row's frame and reported there as measured
// with the truth circle, as in OTB; after that `measured` when OpenCV reports success, `lost`
// otherwise. quality is 1 when measured (OpenCV's trackers expose no confidence), 0 when lost.
// time_s = frame / fps. Throws std::invalid_argument when fps is not > 0.
std::vector<TrajectoryRow> RunPeer(PeerKind kind, const FrameSource& frames, double fps,
                                   const std::vector<GroundTruthRow>& initial_truth);

}  // namespace sphere
