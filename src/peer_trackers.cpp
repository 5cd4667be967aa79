#include "sphere/peer_trackers.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>
#include <string>

#include <opencv2/tracking.hpp>
#include <opencv2/tracking/tracking_legacy.hpp>
#include <opencv2/video/tracking.hpp>
#include <opencv2/videoio.hpp>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

// The smallest box OpenCV's trackers accept without degenerate features, px.
constexpr double kMinBoxSidePx = 4.0;

struct Kind {
  PeerKind kind;
  const char* name;
};
constexpr Kind kKinds[] = {
    {PeerKind::kKcf, "kcf"},
    {PeerKind::kCsrt, "csrt"},
    {PeerKind::kMedianFlow, "medianflow"},
    {PeerKind::kBoosting, "boosting"},
    {PeerKind::kMosse, "mosse"},
    {PeerKind::kMil, "mil"},
};

cv::Rect2d BoxOfCircle(const Circle& circle) {
  const double side = std::max(kMinBoxSidePx, 2.0 * circle.r);
  return {circle.cx - side / 2.0 + 0.5, circle.cy - side / 2.0 + 0.5, side, side};
}

Circle CircleOfBox(const cv::Rect2d& box) {
  return {box.x + box.width / 2.0 - 0.5, box.y + box.height / 2.0 - 0.5,
          (box.width + box.height) / 4.0};
}

}  // namespace

const char* ToString(PeerKind kind) {
  for (const Kind& k : kKinds) {
    if (k.kind == kind) return k.name;
  }
  return "kcf";
}

std::optional<PeerKind> PeerKindFromString(std::string_view text) {
  for (const Kind& k : kKinds) {
    if (text == k.name) return k.kind;
  }
  return std::nullopt;
}

std::vector<PeerKind> AllPeerKinds() {
  std::vector<PeerKind> kinds;
  for (const Kind& k : kKinds) kinds.push_back(k.kind);
  return kinds;
}

struct PeerTracker::Impl {
  cv::Ptr<cv::Tracker> modern;          // KCF, CSRT, MIL: the OpenCV 4.5+ API (integer boxes)
  cv::Ptr<cv::legacy::Tracker> legacy;  // MedianFlow, Boosting, MOSSE: only in cv::legacy
  cv::Mat bgr;                          // scratch: the frame as 8-bit BGR
};

PeerTracker::PeerTracker(PeerKind kind) : kind_(kind), impl_(std::make_unique<Impl>()) {}
PeerTracker::~PeerTracker() = default;

std::unique_ptr<PeerTracker> PeerTracker::Create(PeerKind kind) {
  return std::unique_ptr<PeerTracker>(new PeerTracker(kind));
}

bool PeerTracker::Init(const cv::Mat& frame, const Circle& circle) {
  impl_->modern.reset();
  impl_->legacy.reset();
  if (!DescribeFrameProblem(frame).empty() || !std::isfinite(circle.cx) ||
      !std::isfinite(circle.cy) || !(circle.r > 0.0)) {
    return false;
  }
  ToBgr8(frame, &impl_->bgr);
  const cv::Rect2d box = BoxOfCircle(circle);
  const cv::Rect2d image(0, 0, impl_->bgr.cols, impl_->bgr.rows);
  if ((box & image).area() <= 0.0) return false;
  // OpenCV signals bad boxes with exceptions; here they are a per-marker outcome.
  try {
    switch (kind_) {
      case PeerKind::kKcf:
        impl_->modern = cv::TrackerKCF::create();
        break;
      case PeerKind::kCsrt:
        impl_->modern = cv::TrackerCSRT::create();
        break;
      case PeerKind::kMil:
        impl_->modern = cv::TrackerMIL::create();
        break;
      case PeerKind::kMedianFlow:
        impl_->legacy = cv::legacy::TrackerMedianFlow::create();
        break;
      case PeerKind::kBoosting:
        impl_->legacy = cv::legacy::TrackerBoosting::create();
        break;
      case PeerKind::kMosse:
        impl_->legacy = cv::legacy::TrackerMOSSE::create();
        break;
    }
    // The modern API takes integer boxes: round the corner and the side, keeping the centre.
    const int side = static_cast<int>(std::lround(box.width));
    const cv::Rect int_box(static_cast<int>(std::lround(circle.cx - side / 2.0 + 0.5)),
                           static_cast<int>(std::lround(circle.cy - side / 2.0 + 0.5)), side, side);
    if (impl_->legacy) {
      // Boosting crashes (SIGSEGV in TrackerStateEstimatorAdaBoosting, OpenCV 4.6) when its
      // box has fractional coordinates: give it the integer box too.
      const cv::Rect2d legacy_box = kind_ == PeerKind::kBoosting ? cv::Rect2d(int_box) : box;
      if (!impl_->legacy->init(impl_->bgr, legacy_box)) {
        impl_->legacy.reset();
        return false;
      }
      return true;
    }
    impl_->modern->init(impl_->bgr, int_box);
    return true;
  } catch (const cv::Exception&) {
    impl_->modern.reset();
    impl_->legacy.reset();
    return false;
  }
}

std::optional<Circle> PeerTracker::Update(const cv::Mat& frame) {
  if ((!impl_->modern && !impl_->legacy) || !DescribeFrameProblem(frame).empty()) {
    return std::nullopt;
  }
  ToBgr8(frame, &impl_->bgr);
  try {
    if (impl_->legacy) {
      cv::Rect2d box;
      if (!impl_->legacy->update(impl_->bgr, box)) return std::nullopt;
      return CircleOfBox(box);
    }
    cv::Rect box;
    if (!impl_->modern->update(impl_->bgr, box)) return std::nullopt;
    return CircleOfBox(cv::Rect2d(box));
  } catch (const cv::Exception&) {
    // A tracker whose box has left the frame can throw from its feature extraction.
    return std::nullopt;
  }
}

FrameSource OpenVideoFrameSource(const std::string& path) {
  auto capture = std::make_shared<cv::VideoCapture>(path);
  if (!capture->isOpened()) throw std::runtime_error(path + ": cannot open as video or images");
  return [capture](int /*frame_index*/, cv::Mat* bgr) { return capture->read(*bgr); };
}

std::vector<TrajectoryRow> RunPeer(PeerKind kind, const FrameSource& frames, double fps,
                                   const std::vector<GroundTruthRow>& initial_truth) {
  if (!(fps > 0.0) || !std::isfinite(fps)) {
    throw std::invalid_argument("RunPeer: fps is " + std::to_string(fps) + "; it must be > 0.");
  }
  struct Marker {
    GroundTruthRow start;
    std::unique_ptr<PeerTracker> tracker;
    bool initialised = false;
  };
  std::map<int, Marker> markers;  // by id, so rows come out in id order
  for (const GroundTruthRow& row : initial_truth) {
    auto [it, inserted] = markers.try_emplace(row.id);
    if (inserted || row.frame < it->second.start.frame) it->second.start = row;
  }
  for (auto& entry : markers) entry.second.tracker = PeerTracker::Create(kind);

  std::vector<TrajectoryRow> rows;
  cv::Mat frame;
  for (int index = 0; frames(index, &frame); ++index) {
    for (auto& [id, marker] : markers) {
      if (index < marker.start.frame) continue;
      TrajectoryRow row;
      row.frame = index;
      row.time_s = index / fps;
      row.id = id;
      std::optional<Circle> circle;
      if (index == marker.start.frame) {
        marker.initialised = marker.tracker->Init(frame, marker.start.circle);
        if (marker.initialised) circle = marker.start.circle;
      } else if (marker.initialised) {
        circle = marker.tracker->Update(frame);
      }
      if (circle) {
        row.circle = *circle;
        row.status = MarkerStatus::kMeasured;
        row.quality = 1.0;
      }
      rows.push_back(row);
    }
  }
  return rows;
}

}  // namespace sphere
