// Sub-pixel circle refinement from edge points sampled along radial lines.
//
// Pipeline: rays from the current centre; on each ray an edge point (coarse passes: the
// gradient maximum with parabolic sub-pixel interpolation); an algebraic fit (Kasa 1976) then
// a geometric fit with Tukey's biweight by IRLS; repeated with a narrower band around the fit.
//
// The final pass can locate each edge with a photometric model instead of the gradient peak
// (EdgeLocator::kShadedProfile). Why: on a shaded sphere the dark limb meets its own shadow,
// so the step there has little contrast while the shading inside keeps rising towards the lit
// side; the gradient maximum then slides inward on the dark side and a plain edge fit is
// biased toward the lit side (measured in circle_refinement_test). The model describes each
// radial profile as a PSF-blurred step between two locally linear sides (the shaded interior
// and the locally estimated background or shadow). For a symmetric PSF the edge is where the
// profile crosses the mean of the two side lines, whatever their slopes, so the estimate does
// not depend on the light direction; rays are weighted by their step contrast and rays with
// no usable contrast are dropped instead of pulled. (Model-based edge location in the spirit
// of Nalwa and Binford 1986, "On detecting edges".)
//
// The crossing itself is exact only for locally linear sides; a shaded sphere's interior is not
// (the Lambert limb steepens towards the rim, and at small r the inside window reaches the
// highlight's tail), so the lit side's edges still sat ~0.25 px outside the rim at r < 12. With
// shading_correction, a photometric model of the disc (ambient + max(0, L.n) + a Blinn-like
// lobe exp(m (n.h - 1)), n from the disc geometry; Phong 1975, Blinn 1977) is fitted to its
// interior, blurred by a PSF calibrated on the measured edge width, and the locator's own
// offset on that model is subtracted ray by ray before a refit; the correction is skipped when
// the model's blurred limb does not match the image's. Raw candidates only (no radius prior).
#pragma once

#include <array>
#include <optional>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/types.hpp"

namespace sphere {

enum class EdgeLocator {
  kGradientPeak,   // plain: maximum of the radial derivative, parabolic sub-pixel peak
  kShadedProfile,  // photometric: half-contrast crossing of a blurred step with sloped sides
};
// "gradient_peak", "shaded_profile".
const char* ToString(EdgeLocator locator);
std::optional<EdgeLocator> EdgeLocatorFromString(std::string_view text);

struct RefinedCircle {
  Circle circle;               // px
  double fit_residual_px = 0;  // px, RMS geometric residual of the inlier edge points
  double edge_support = 0;     // 0..1, share of rays with an inlier edge of enough contrast
  double mean_contrast = 0;    // gray levels, mean |step| of the inlier edges
  bool converged = false;      // the geometric fit converged
  // px, Gaussian sigma of the rim's transition measured by the final pass (lens, motion and
  // codec blur; kShadedProfile only, else the options' psf_sigma_px)
  double edge_sigma_px = 0;
};

class CircleRefiner {
 public:
  struct Options {
    int radial_samples = 48;      // number of rays, 8..720
    double search_band = 0.9;     // first pass searches r0 * (1 +- search_band), (0, 1]
    double sample_step_px = 0.5;  // px, spacing of samples along a ray, 0.1..2
    EdgeLocator edge_locator = EdgeLocator::kShadedProfile;  // final pass
    double profile_half_width_px = 4.0;  // px, 2..20, half-length of a profile (final pass);
                                         // widened to 0.15 r for big circles, capped at 8 px
    double psf_sigma_px = 0.8;           // px, 0..5, expected blur; sets the model's step width and
                                         // corrects the blurred disc's inward 50 % contour shift
    bool limb_model = false;  // kShadedProfile: refine each crossing with the blurred limb model
    bool shading_correction = true;    // kShadedProfile: fit a photometric model of the shaded
                                       // sphere to the disc and remove the edge locator's offset
                                       // it predicts on each ray (see the .cpp)
    double max_edge_sigma_px = 1.5;    // px, (0, 10]: a wider transition (Gaussian sigma) is
                                       // shading or a soft shadow, not the rim (final pass)
    double min_edge_contrast = 6;      // gray levels, >= 0, weaker steps are not edges
    int passes = 3;                    // 2..6, band-narrowing passes (the last uses edge_locator)
    int max_iterations = 10;           // 1..100, IRLS iterations per fit
    double min_inlier_px = 0.6;        // px, > 0, floor of the robust scale for inliers
    double min_edge_support = 0.3;     // 0..1, Refine fails below this share of supporting rays
    double max_normal_angle_deg = 30;  // deg, 5..90: an edge whose image gradient is further
                                       // than this from the circle's normal is not on its rim
                                       // (an occluder's edge crossing the ray); 90: no check
    void Validate() const;
  };

  explicit CircleRefiner(const Options& options);

  // Sub-pixel centre and radius from `initial` (within ~30 % of the radius and ~0.5 r of the
  // centre). `gray` is 8-bit single channel, in the coordinates of `initial`. Returns false
  // (and leaves a best-effort `out`) when no consistent circle is found. Works on an arc of
  // 180 degrees or more (half-occluded marker): unsupported rays are outliers, not pulls.
  bool Refine(const cv::Mat& gray, const Circle& initial, RefinedCircle* out) {
    return Refine(gray, initial, 0.0, out);
  }
  // As above, with a Gaussian prior on the radius: initial.r with 1-sigma `radius_sigma_px`
  // (<= 0: none). Why: when the dark limb meets a background of the same brightness (or the
  // codec wipes it), only the lit arc is seen, and an arc of ~180 degrees fixes the centre only
  // as well as the radius is known; a tracker knows the radius from previous frames.
  bool Refine(const cv::Mat& gray, const Circle& initial, double radius_sigma_px,
              RefinedCircle* out) {
    return Refine(gray, initial, radius_sigma_px, 0.0, out);
  }
  // As above, with the 1-sigma position uncertainty of `initial` (`centre_sigma_px` > 0; <= 0:
  // unknown, the first pass searches search_band). Why: a tracker's prediction is good to a
  // pixel or two, and the wide first search then finds a specular highlight or a clutter
  // edge stronger than a low-contrast rim on many rays; the rim itself is only searched
  // where the prior allows it (+-2.5 sigma of centre and radius, at least +-2 px).
  bool Refine(const cv::Mat& gray, const Circle& initial, double radius_sigma_px,
              double centre_sigma_px, RefinedCircle* out);

  // Diagnostics: the edge points the last Refine's final fit used, in `gray` coordinates.
  void LastEdgePoints(std::vector<cv::Point2d>* points) const;

  const Options& options() const { return options_; }

 private:
  struct EdgePoint {
    double x = 0, y = 0;
    double weight = 0;      // relative confidence, > 0
    double contrast = 0;    // gray levels, signed step inside minus outside
    double gx = 0, gy = 0;  // unit image gradient at the point; (0, 0) when too weak to tell
    // Gray levels of the step's two sides next to the point (inside: towards the centre);
    // has_levels false when the ray was too short to measure them.
    double inside_level = 0, outside_level = 0;
    bool has_levels = false;
  };
  // Up to kMaxEdges edge hypotheses on one ray; the fit uses the one nearest the circle.
  static constexpr int kMaxEdges = 3;
  struct Ray {
    EdgePoint edges[kMaxEdges];
    int count = 0;
    int active = -1;         // index into edges used by the last fit, -1 when none
    double active_dist = 0;  // px, distance of edges[active] from the last fit's centre
    // Model pass: the locator's outside side, v = outside_level + outside_slope * (rho - edge
    // rho), rho along the ray from the pass's centre (gray levels, gray levels / px).
    double outside_level = 0, outside_slope = 0;
    double shading_offset_px = 0;  // px, the shading correction applied to edges[0]
  };
  // Photometric model of the shaded sphere over its disc, in terms of the unit surface normal
  // n (from the disc geometry): ambient + max(0, light . n) + specular exp(sharpness (n.h - 1)),
  // h the half vector between the light and the (distant) camera. Gray levels.
  struct ShadingModel {
    double ambient = 0;
    double lx = 0, ly = 0, lz = 0;  // albedo * diffuse * unit direction to the light
    double specular = 0, sharpness = 0;
    double hx = 0, hy = 0, hz = 1;
    double Eval(double ux, double uy) const;  // (ux, uy) = (p - centre) / r, inside the disc
  };
  struct ShadeSample {
    double ux = 0, uy = 0, uz = 0;  // unit normal
    double value = 0;               // gray levels
  };
  bool SampleRay(const cv::Mat& gray, double cx, double cy, double dx, double dy, double rho0,
                 double rho1);
  // Local maxima of |d profile / d rho| into `ray` (strongest first), rho relative to rho0.
  void GradientPeaks(double cx, double cy, double dx, double dy, double rho0, int max_edges,
                     Ray* ray);
  // Half-contrast crossing of a blurred step with linear sides; `width_px` is the apparent
  // Gaussian sigma of the transition.
  bool ShadedProfileEdge(const cv::Mat& gray, double cx, double cy, double dx, double dy,
                         double rho_guess, double* rho, double* contrast, double* width_px,
                         double* outside_level, double* outside_slope);
  // The crossing estimator itself, on profiles from `fill(rho0, rho1)` (into profile_).
  template <typename Fill>
  bool LocateCrossing(Fill&& fill, double rho_guess, double* rho, double* contrast,
                      double* width_px, double* outside_level, double* outside_slope);
  // Fits shading_candidates_ to the disc of `c` (rays with an inlier edge only); false when
  // no model describes the disc.
  bool FitShading(const cv::Mat& gray, const Circle& c);
  // Where LocateCrossing puts the rim of the ray (from `origin`, direction i) on the blurred
  // shading_ model of `c` blurred by sigma_px, minus where it is: the estimator's own offset
  // there; `width_px` the transition width it reports. With `gray`, `mismatch` is the RMS
  // difference (gray levels) between the image's profile inside the rim and the model's
  // placed on the corrected edge.
  bool PredictedEdgeOffset(const cv::Point2d& origin, int i, const Circle& c, double rho_guess,
                           double sigma_px, double* offset_px, double* width_px,
                           const cv::Mat* gray = nullptr, double* mismatch = nullptr);
  // Least-squares fit of the PSF-blurred limb model (see the .cpp) along one ray, from
  // `rho_guess`; updates rho and contrast.
  bool LimbModelEdge(const cv::Mat& gray, double cx, double cy, double dx, double dy,
                     double sigma_px, double* rho, double* contrast);
  static void BuildLimbTables();
  double LimbModelCost(double edge_t, double sigma_px, double t0, double* contrast) const;
  // Consensus start (best of the current circle and circles through ray triplets).
  Circle ConsensusStart(const Circle& current, const Circle& initial, double tolerance_px);
  // As ConsensusStart, for a seed whose visible arc may be short (see Refine): plausible
  // hypotheses only, refitted, scored per angular sector, enclosing circles preferred.
  Circle ArcConsensusStart(const Circle& current, const Circle& initial, double tolerance_px);
  // Algebraic circle through each ray's edge nearest `around` (within tolerance_px).
  bool KasaFit(const Circle& around, double tolerance_px, Circle* out) const;
  // Drops the edge hypotheses of the rim's minority polarity whose limb side is at the
  // background's level (see the .cpp).
  void DropBackgroundSteps();
  // Sets e->gx, e->gy from a Sobel gradient of `gray` at the point.
  static void EdgeNormal(const cv::Mat& gray, EdgePoint* e);
  // The edge's gradient is within max_normal_angle_deg of the normal of `c` (either sign).
  bool AlongNormal(const EdgePoint& e, const Circle& c) const;
  bool FitCircle(const Circle& initial, double radius_sigma_px, Circle* circle, double* rms,
                 bool* converged);

  Options options_;
  std::vector<double> profile_;     // samples along the current ray
  std::vector<double> derivative_;  // GradientPeaks: d profile_ / d rho per sample
  std::vector<Ray> rays_;
  std::vector<cv::Point2d> directions_;  // unit ray directions
  double ray_step_px_ = 0.5;             // sample spacing of the current pass
  int derivative_half_ = 1;  // GradientPeaks' stencil half-width at ray_step_px_, in samples
  double min_contrast_ = 6;  // edge contrast floor of the current pass
  std::vector<double> scratch_, widths_;
  // LocateCrossing's sums over sample positions alone (not over the samples): the same for
  // every ray and iteration of a pass, so kept for the last profile geometry.
  struct PositionSums {
    double s = 0, st = 0, stt = 0;
  };
  struct CrossingGeometry {
    double t0 = 0, step = 0, cross_half = -1;
    int n = -1, last_inside = -1, first_outside = -1;
    PositionSums inside, outside, crossing;  // the two side fits' samples, the crossing's
    int crossing_first = 0, crossing_last = -1;
  };
  const CrossingGeometry& CrossingGeometryFor(double t0, double step, double cross_half, int n,
                                              int last_inside, int first_outside);
  CrossingGeometry crossing_geometry_;
  std::vector<double> crossing_t_;  // px, t of each sample of crossing_geometry_'s profile
  std::vector<int> eligible_;       // rays the consensus draws triplets from
  std::vector<double> sectors_;     // consensus cost per angular sector of a hypothesis
  double inlier_px_ = 0;            // inlier threshold of the last FitCircle
  double last_sigma_px_ = 0.8;      // blur estimated by the last model pass
  double min_normal_cos_ = 0;       // cos(max_normal_angle_deg)
  bool normals_measured_ = false;   // this Refine sets edges' gradients (EdgeNormal)
  ShadingModel shading_;            // the model PredictedEdgeOffset uses
  std::array<ShadingModel, 2> shading_candidates_;  // FitShading's: matte and glossy starts
  std::array<double, 2> shading_scales_{};          // their robust residual, gray levels
  int shading_count_ = 0;
  std::vector<ShadeSample> shade_samples_;
  std::vector<double> model_cells_, model_blurred_;  // PredictedEdgeOffset's fine grid
  std::vector<double> blur_kernel_;                  // cell weights of the PSF on that grid
  double blur_kernel_sigma_ = -1;                    // px, sigma blur_kernel_ was built for
};

}  // namespace sphere
