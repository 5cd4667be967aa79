// Colour detector: HSV mask of a marker signature, morphology, connected components, circles.
//
// Gray frames carry no hue or saturation: on a 1-channel frame only the V range of the
// signature is tested (hue and saturation ranges are ignored), so a gray-frame mask is a
// brightness window.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/circle_candidate.hpp"
#include "sphere/types.hpp"

namespace sphere {

// HSV ranges that sign a marker, in OpenCV's HSV: H 0..179, S and V 0..255, bounds inclusive.
struct HsvSignature {
  int hue_min = 0;    // 0..179; hue_min > hue_max means the range wraps around 0 (reds)
  int hue_max = 179;  // 0..179
  int sat_min = 0;    // 0..255, <= sat_max; gray markers: low saturation
  int sat_max = 60;   // 0..255
  int val_min = 60;   // 0..255, <= val_max
  int val_max = 255;  // 0..255
  // Throws std::invalid_argument naming the field, its value and the range.
  void Validate() const;
  // True when (h, s, v) is inside the ranges (hue with wrap-around).
  bool Contains(int h, int s, int v) const;
};

// Robust percentile estimate of a signature from labelled discs: the HSV values of the pixels
// inside 0.8 r of each circle in `circles[i]` on `frames[i]` (gray, BGR or BGRA). `coverage`
// (0.5..1) is the share of those pixels the signature should accept: hue is the shortest
// circular arc holding `coverage` of the hues (full range when the pixels are mostly
// unsaturated, i.e. a gray marker), S and V are central percentile windows. A coloured
// marker's windows then allow for other light: V from half its floor up to 255, S from 0.8 of
// its floor (see the .cpp). Throws std::invalid_argument when sizes differ, no pixel is
// labelled or coverage is out of range.
HsvSignature EstimateSignature(const std::vector<cv::Mat>& frames,
                               const std::vector<std::vector<Circle>>& circles, double coverage);

class HsvDetector {
 public:
  struct Options {
    HsvSignature signature;
    // More signatures whose masks are OR-ed with `signature` (markers of several colours).
    std::vector<HsvSignature> extra_signatures;
    int morphology_kernel_px = 3;  // px, 0 or 1 disables, otherwise odd in 3..31 (open + close)
    double min_radius_px = 4;      // px, > 0, <= max_radius_px
    double max_radius_px = 60;     // px, <= 1000
    double min_fill_ratio = 0.5;   // 0..1, component area / (pi r^2) below this is rejected
    int downscale = 1;             // 1..8, the ROI is shrunk by this factor before masking
    int max_candidates = 32;       // 1..10000, largest components kept
    // A component rejected as a whole (larger than max_radius_px or too ragged) is eroded by
    // a disc of split_erosion_share * min_radius_px (then deeper, for markers overlapping
    // each other) and its cores searched for discs: a solid
    // marker survives the erosion, while the speckled or thin surface of similar colour it
    // touches (a sleeve in low light, a rim) falls apart. A core is kept as a disc when it
    // passes the radius and fill tests (radius = core + erosion) and at most
    // split_max_ring_share of the ring 1.25..1.6 r around it matches the signature.
    bool split_merged_components = true;  // MarkerDetector: full-frame mode only
    double split_erosion_share = 0.6;     // 0.1..0.95, share of min_radius_px eroded
    double split_max_ring_share = 0.4;    // 0..1
    // A component that is a capsule (a disc swept along a line: a marker moving during the
    // exposure) of radius min_radius_px..max_radius_px is also proposed as a smear
    // (CircleCandidate::smear_length_px), listed last (after the split discs), whether or not
    // it passed as a disc: it is elongated by kMinSmearElongation..kMaxSmearElongation
    // (length over width of its oriented extents), point-symmetric (kMinSmearSymmetry of its
    // pixels mirrored through its box centre are in it too), fills min_fill_ratio of the
    // capsule its extents span and has round ends (at most kMaxSmearCornerShare of its pixels
    // outside that capsule); its radius is that of a capsule of its length and area.
    bool find_smears = true;  // MarkerDetector: full-frame mode only
    // A component cut by one edge of the roi (a marker partly outside the frame) is placed
    // from its uncut extent: its radius is half its extent along the edge, its centre that
    // radius in from its uncut end, instead of the middle of its box (which sits inward of the
    // true centre by up to half a radius); its fill_ratio counts the part of that disc in
    // view. Only for a component cut on one side, less deep than it is wide but at least half
    // as deep (half the disc or more in view: a corner, a strip across the roi or a thin cap
    // gives no diameter to measure).
    bool place_clipped_discs = true;  // MarkerDetector: full-frame mode only
    static constexpr double kMinSmearElongation = 1.25;
    static constexpr double kMaxSmearElongation = 8.0;
    static constexpr double kMinSmearSymmetry = 0.8;
    static constexpr double kMaxSmearCornerShare = 0.025;
    void Validate() const;
  };

  explicit HsvDetector(const Options& options);

  // Detect's `used` default: the caller reads every candidate.
  static constexpr std::size_t kAllCandidates = static_cast<std::size_t>(-1);

  // Appends candidates found in `roi` of `frame` (gray, BGR or BGRA; see frame_format.hpp) to
  // `out`, in frame coordinates, largest first, then the discs split out of merged components
  // (see split_merged_components), then the smears (see find_smears). colour_score and
  // fill_ratio are set.
  // `used`: how many of the appended candidates the caller reads (it drops the rest); once that
  // many whole components are found, the split discs that would follow them are not searched.
  // Throws std::invalid_argument for an empty or unusable frame or an roi not inside the frame.
  void Detect(const cv::Mat& frame, const cv::Rect& roi, std::vector<CircleCandidate>* out,
              std::size_t used = kAllCandidates);

  // Only the signature mask of `roi` (no morphology, no components): enough for ColourScore.
  // Same frame and roi rules as Detect.
  void ComputeMask(const cv::Mat& frame, const cv::Rect& roi);

  // Detect, on the mask of the last ComputeMask(frame, roi) instead of computing it again
  // (a colour conversion of the window): the caller guarantees that `frame` is the one that
  // call saw, unchanged. A different roi computes the mask as Detect does.
  void DetectWithLastMask(const cv::Mat& frame, const cv::Rect& roi,
                          std::vector<CircleCandidate>* out, std::size_t used = kAllCandidates);

  // Share (0..1) of the pixels of `circle`'s disc, inside the last Detect's roi, that matched
  // the signature (before morphology). 0 when the disc misses that roi.
  double ColourScore(const Circle& circle) const;
  // The mask ColourScore reads: the last ComputeMask's or Detect's roi, shrunk by downscale.
  const cv::Mat& signature_mask() const { return raw_mask_; }

  // Bounding boxes (frame coordinates) of the last Detect's components rejected as a whole
  // (larger than max_radius_px or too ragged, and at least a min_radius_px disc in area),
  // largest first, at most kMaxMergedBoxes: where a marker may have merged with a surface of
  // its own colour, for a shape-based search inside them (MarkerDetector, full frame).
  static constexpr int kMaxMergedBoxes = 16;
  const std::vector<cv::Rect>& merged_boxes() const { return merged_boxes_; }

  // Sizes the per-call scratch for rois up to `largest_roi` (8-bit BGR or gray frames), so
  // that no later call within it allocates.
  void Reserve(const cv::Size& largest_roi);

  const Options& options() const { return options_; }

 private:
  // Splits merged components only while out holds fewer than `split_below` candidates.
  void ComponentsOf(const cv::Mat& raw, const cv::Rect& roi, std::vector<CircleCandidate>* out,
                    std::size_t split_below);
  // Discs in the eroded component `label` of the last ComponentsOf (see split_merged_components).
  void DiscsInMergedComponent(int label, const cv::Rect& roi, std::vector<CircleCandidate>* out);
  // True, with *smear set (frame coordinates), when component `label` of the last
  // ComponentsOf is a smeared marker (see find_smears).
  bool SmearOf(int label, const cv::Rect& roi, CircleCandidate* smear) const;
  // Adds component `label`'s box to merged_boxes_ (frame coordinates).
  void RecordMergedBox(int label, const cv::Rect& roi);
  // The discs among the cores in core_mask_ (a merged component's box at (bx, by) eroded by
  // `erosion` px), skipping those inside the discs found since out[first_found]. False when
  // out is full.
  bool CoresToDiscs(int bx, int by, double erosion, std::size_t first_found, const cv::Rect& roi,
                    std::vector<CircleCandidate>* out);

  Options options_;
  cv::Rect roi_;
  cv::Mat src_view_;  // 8-bit (shrunk) view of the last roi
  cv::Mat sig_mask_;  // of the last Detect, frame coordinates
  cv::Mat bgr_, small_, hsv_, raw_mask_, mask_, tmp_mask_, morph_, kernel_;
  cv::Mat labels_, stats_;
  // Pixels of the images above (see internal::ScratchMat): window sizes change every frame.
  cv::Mat small_storage_, hsv_storage_, raw_mask_storage_, mask_storage_, tmp_mask_storage_;
  cv::Mat morph_storage_, sig_mask_storage_, labels_storage_, stats_storage_;
  // One signature passing every hue: its verdict on a colour by [max * 256 + min] channel
  // (255 or 0; see MaxMinMask in the .cpp). Null otherwise: the mask is computed from HSV.
  // Shared (read-only) by every detector of the same signature: an engine builds ~80
  // detectors and one 64 KB table each was ~5 MB of page faults at start-up.
  std::shared_ptr<const std::vector<std::uint8_t>> max_min_match_;
  std::vector<cv::Point> kernel_offsets_;        // non-zero cells of kernel_, from its centre
  std::vector<int> order_, parent_, roots_;      // components: union-find parents, their roots
  std::vector<std::array<int, 6>> label_stats_;  // box, area, first 2x2 block per label
  // Splitting merged components: the rejected ones, a chamfer distance map of one of them and
  // the components of its eroded core (own buffers: labels_/stats_ are still being read).
  std::vector<int> merged_;
  std::vector<CircleCandidate> split_;   // discs found in them, appended after all components
  std::size_t split_cap_ = 0;            // split_ is full at this size (see ComponentsOf)
  std::vector<CircleCandidate> smears_;  // this call's smears, all signatures (see find_smears)
  std::vector<cv::Rect> merged_boxes_;   // see merged_boxes()
  cv::Mat distance_, core_mask_, core_labels_, core_stats_;
  cv::Mat distance_storage_, core_mask_storage_, core_labels_storage_, core_stats_storage_;
  std::vector<int> core_parent_, core_roots_;
  std::vector<std::uint8_t> unresolved_;  // per core root label: to be eroded deeper
  std::vector<std::array<int, 6>> core_label_stats_;
};

}  // namespace sphere
