// Kernelized correlation filter (Henriques, Caseiro, Martins & Batista, "High-speed tracking
// with kernelized correlation filters", TPAMI 2015) for the translation of one marker.
//
// Own implementation rather than cv::TrackerKCF, for what the engine needs: the template is a
// fixed small patch resampled to the marker's current radius (so scale changes reported by the
// point tracker are followed and the cost does not grow with the radius), the peak is located
// to sub-pixel precision, and the peak-to-sidelobe ratio (PSR) is exposed as a confidence.
#pragma once

#include <opencv2/core.hpp>

#include "sphere/internal/patch_sampling.hpp"
#include "sphere/types.hpp"

namespace sphere {

struct KcfResult {
  cv::Point2d centre;  // image px, new marker centre (the search centre when lost)
  double psr = 0.0;    // peak-to-sidelobe ratio of the response, >= 0
  double peak = 0.0;   // maximum of the response (1 for a perfect match)
  bool lost = true;    // psr < Options::min_psr, peak < Options::min_peak, or not initialised
};

class KcfTracker {
 public:
  struct Options {
    // cells, power of two in [16, 128]: side of the square template and of its DFTs.
    int template_size = 32;
    // ratio in [1.5, 8]: side of the search window over the marker's diameter; the window must
    // hold the marker plus the largest expected motion between frames.
    double padding = 2.5;
    // > 0: bandwidth of the Gaussian kernel on contrast-normalised intensities.
    double kernel_sigma = 0.5;
    // > 0: ridge regularisation of the filter.
    double lambda = 1e-4;
    // (0, 0.5]: sigma of the Gaussian label over the marker's diameter (in cells).
    double output_sigma_factor = 0.1;
    // (0, 1]: model learning rate per tracked frame.
    double interp_factor = 0.075;
    // (0, 1]: model learning rate when re-seeded on a detected circle (trusted more).
    double reseed_interp_factor = 0.25;
    // >= 0: a response whose PSR is below this is reported lost.
    double min_psr = 4.0;
    // [0, 1): a response peak below this is reported lost. A match scores ~1 (the label's
    // peak); an unrelated patch of textured background scored ~0.06 in our tests.
    double min_peak = 0.25;
    // [0, 3]: extra detections from the found centre, which remove the cosine window's pull
    // towards the search centre (each costs a detection, ~4 small DFTs).
    int refine_passes = 1;
    // Throws std::invalid_argument naming the first bad field, its value and the rule.
    void Validate() const;
  };

  // Default options (declared apart: a nested struct's default member initialisers are not
  // usable in a default argument inside the enclosing class).
  KcfTracker();
  explicit KcfTracker(const Options& options);

  // Learns the model from scratch on `circle` in `frame` (8/16-bit gray, BGR or BGRA; only the
  // patch is converted). Throws std::invalid_argument when the frame is unusable, the radius
  // is not finite and > 0, or the circle's box does not overlap the frame.
  void Init(const cv::Mat& frame, const Circle& circle);
  // Detect around `search_centre`, then (unless lost) learn at the found centre with
  // interp_factor. Returns lost when not initialised.
  KcfResult Update(const cv::Mat& frame, const cv::Point2d& search_centre);
  // Response peak around `search_centre`, without learning.
  KcfResult Detect(const cv::Mat& frame, const cv::Point2d& search_centre);
  // Blends the model with the patch on `circle` at `rate` in (0, 1] and adopts its radius.
  void Learn(const cv::Mat& frame, const Circle& circle, double rate);
  // Re-learns on a detected circle (model interpolation at reseed_interp_factor).
  void Reseed(const cv::Mat& frame, const Circle& circle);

  bool initialized() const { return initialized_; }
  // Radius the template is scaled to; the combined tracker sets it from the point tracker.
  double radius_px() const { return radius_px_; }
  void set_radius_px(double radius_px);
  const Options& options() const { return options_; }

 private:
  KcfResult DetectOnce(const cv::Mat& frame, const cv::Point2d& search_centre);
  internal::PatchFrame FrameAt(const cv::Point2d& centre) const;
  // Samples the patch at `where` into features_ and its spectrum into `spectrum`.
  void ExtractFeatures(const cv::Mat& frame, const internal::PatchFrame& where, cv::Mat* spectrum,
                       double* squared_norm);
  // Spectrum of the Gaussian kernel correlation of two feature spectra (paper, eq. 31).
  void GaussianCorrelation(const cv::Mat& xf, double xx, const cv::Mat& yf, double yy, cv::Mat* kf);

  Options options_;
  bool initialized_ = false;
  double radius_px_ = 0.0;
  int exclusion_half_width_ = 2;

  // Model (frequency domain, CV_32FC2) and constant buffers.
  cv::Mat model_xf_, model_alphaf_, label_f_, window_;
  double model_xx_ = 0.0;
  // Scratch, reused every frame.
  cv::Mat patch8_, features_, zf_, xf_, kf_, product_, spatial_, response_;
};

}  // namespace sphere
