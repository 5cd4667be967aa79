// How far a marker's calibrated first look is from its well-supported fits, and whether that
// is far enough to stop using the look.
#pragma once

namespace sphere::internal {

// Keeps the distance between a marker's first-look match and its well-supported fit, one
// sample per such fit, as a mean that halves the weight of the older samples at each new one,
// and says when the look should be refused: once that mean is over a bound. Only once at
// least kMinSamples samples are in: a single fit can itself be off (a fit beside another
// marker on a re-encoded clip was 2.1 px off the truth where the look was 0.18 px off), and
// taken alone it decided for good when no second well-supported fit came (distractors, seed 3
// re-encoded with libx264 crf 23: marker 4's look refused on frames 113..239 from one sample
// at 1.57 px, the output up to 4.7 px off). A look whose circle really was off disagrees with
// every fit, so the refusal comes kMinSamples - 1 fits later.
class FirstLookAgreement {
 public:
  // 3: the fewest samples in which one outlier is outvoted by the mean's halving (one at x
  // among agreeing ones near 0 weighs x / 2 after the next). The refusal of a look started 1
  // px off (approach preset), which the bound is for, comes two fits later: sphere_tracker
  // from such a start, median error over the last 120 frames, seeds 42 / 11 / 7 / 2019: 0.317
  // / 0.296 / 0.323 / 0.211 px (refused from the first sample: 0.317 / 0.295 / 0.323 / 0.201).
  static constexpr int kMinSamples = 3;

  void Reset() {
    mean_px_ = 0.0;
    samples_ = 0;
  }

  void Add(double disagreement_px) {
    mean_px_ = samples_ == 0 ? disagreement_px : 0.5 * (mean_px_ + disagreement_px);
    if (samples_ < kMinSamples) ++samples_;
  }

  // True when enough samples are in and their mean is over `max_px`.
  bool Refuses(double max_px) const { return samples_ >= kMinSamples && mean_px_ > max_px; }

  double mean_px() const { return mean_px_; }
  int samples() const { return samples_; }

 private:
  double mean_px_ = 0.0;
  int samples_ = 0;  // saturates at kMinSamples
};

}  // namespace sphere::internal
