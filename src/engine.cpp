#include "sphere/engine.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <opencv2/imgproc.hpp>

#include "sphere/assignment.hpp"
#include "sphere/frame_format.hpp"
#include "sphere/internal/first_look_agreement.hpp"
#include "sphere/internal/lazy_gray.hpp"
#include "sphere/internal/look_normal_sums.hpp"
#include "sphere/internal/ncc_matcher.hpp"
#include "sphere/internal/scratch_mat.hpp"
#include "sphere/rts_smoother.hpp"

namespace sphere {

namespace {

template <typename T>
std::string Describe(const char* field, T value, const char* rule) {
  std::ostringstream s;
  s << "Engine::Options::" << field << " = " << value << " is invalid: it must be " << rule;
  return s.str();
}

// A filtered radius is never reported below this (a circle has a positive radius).
constexpr double kMinOutputRadiusPx = 0.5;
// MeasurementCost: share of a refined fit's rays on its rim below which its disc must also
// look like the marker (half the rim: the refiner's contract for a partly hidden marker).
constexpr double kMinRimShareWithoutLook = 0.5;

// Normalised cross-correlation below which the last frame's look is not found again (a
// marker's own look, blurred alike on consecutive frames, correlates well above this; a
// background patch of another structure does not).
constexpr double kMinLookCorrelation = 0.6;
// px: 1-sigma of a look match's centre. Measured on the fast preset (markers at 18..24
// px/frame, streaks of ~10 px), a frame-to-frame match from the true centre is off by 0.48 px
// median and unbiased (< 0.05 px mean along and across the motion); a 2-D Gaussian with that
// median has sigma 0.41 px. The radius is not measured by it (a loose sigma leaves it to the
// filter).
constexpr double kLookPositionSigmaPx = 0.4;
// Gray levels: standard deviation of a look that is matched to kLookPositionSigmaPx (a gray
// marker over a dark background on a normally exposed frame shows 25..60).
constexpr double kWellLitLookContrast = 20.0;
constexpr double kLookRadiusSigmaPx = 100.0;
// Farthest a fit may lie from a strong look match, in radii, while the prediction is
// unreliable.
constexpr double kMaxFitToLookRadii = 0.5;
// Correlation a look match beyond the gate needs to be taken for a manoeuvre (or to veto a
// fit far from it).
constexpr double kManoeuvreLookCorrelation = 0.7;
// A coasting marker whose position sigma is at most this share of its radius is taken back at
// the score of any measurement (MeasurementCost): the filter's gate (chi^2, 3 dof, 0.999: ~4
// sigma) then spans about a radius around the prediction.
constexpr double kTightCoastSigmaRadii = 0.3;
// LeaveAmbiguousTakeBacksOut: least margin (in MeasurementCost's units, -2 ln of a likelihood
// ratio: 2 is a ratio of e) by which a coasting marker's take-back of a candidate must beat the
// assignment with another coasting marker in its place. Measured on the occlusion preset (15
// renderings: seeds 2019, 7, 11, 3, 42, 5, 13, 21, 99, 101, 202, 303 and 3, 42, 11 re-encoded):
// the wrong take-backs (seeds 202 and 21, 11 re-encoded) beat the swap by 0.11..1.52, the right
// ones by 0.79..6.9. Chosen between 2 and 4 (1 was not run: seed 202's next frame beats the
// swap by 1.25, so it would keep the switch): 4 delayed right take-backs by up to 8 frames (seed
// 21: P@1 0.983 -> 0.973, a failure event more; seed 11: 0.988 -> 0.982); 2 delays them by at
// most 2 frames on these renderings (seed 21: a failure event of one frame at 59 % visible, P@1
// 0.983 -> 0.981).
constexpr double kAmbiguousTakeBackCost = 2.0;
// A coasting marker is taken back only by a candidate whose disc, at the marker's whole-disc
// size, correlates with the marker's first look at least this much (LooksLikeFirstLook). The
// coast's window grows by coast_drift_px_s around a prediction whose velocity may have been set
// by the partial fits of the marker going behind an occluder, and there a piece of background
// of the marker's size and gray level may be the only candidate (occlusion, seed 11: a coast
// 36 px off took an occluder's corner 82 px from its prediction, within the 84 px drift bound,
// and its ids swapped with a neighbour's; that corner correlated at 0.02). A shaded ball
// correlates with its own look wherever enough of it shows; an unrelated patch correlates by
// chance with a standard deviation of about 1 / sqrt(n) for the look's n samples (40..160,
// kFirstLookMaxSamples): a flat noisy disc with an 11 px look (95 samples) did at -0.13..0.17
// from frame to frame (EngineTest.CoastingMarkerIsNotTakenBackByAFlatLookAlike...). Of the
// candidates that passed a coasting marker's drift, size and gray tests (8 presets, seeds 2019,
// 7, 11; 100 candidates), the marker's own discs correlated at 0.22..0.98 (the lowest 50..64 %
// visible, coming out). Chosen among 0.1, 0.2 and 0.25: 0.1 let that test's flat disc through
// within a few frames; 0.25 (3 sigmas at 160 samples) kept the occlusion preset's markers
// coasting past their own discs at 0.22 (seed 7: a failure event more, P@1 0.987 -> 0.985).
constexpr double kMinCoastFirstLookCorrelation = 0.2;
// Floor of the 1-sigma of a smeared disc's fitted centre, as a share of its radius. The fit
// anchors the chain of look shifts (each is relative to the last estimate, so their errors
// add up); measured on the same preset from the true centre, fits are unbiased (< 0.2 px
// mean along and across the motion) but 1.7 px off median for r 9..15 px. A floor below
// that measured spread (0.05 r ~ 0.6 px) is what keeps the chain from drifting behind the
// marker on a turn, where the constant-velocity prediction lags: with 0.15 r the estimates
// trailed by 1.6 px on average, with 0.05 r by 0.2 px.
constexpr double kBlurredFitSigmaRadii = 0.05;
// A fast marker's look match that correlates below kWholeLookCorrelation (not the marker's whole
// look) and lies farther than this share of its radius from the prediction is not taken. A weak
// match has two causes: the smear changed (then the marker is where it was predicted, a right
// match sits on the prediction) or the look slid onto something else (a partly hidden marker's
// look onto its occluder or a neighbour, a smeared streak onto clutter of its shape). Measured on
// the fast preset (seeds 3, 2019, 7, 11, 42, 23, 77: the 76 fast matches below 0.9 after the
// first frames): the 57 right ones (< 2 px off) on a right prediction (< 2 px) lay within 0.31
// radii of it, down to 0.72 correlation; the 3 right ones farther (0.72..1.04 radii) were off a
// prediction itself 7..11 px off, two of them the frame after a wrong weak match had pulled it
// there. The wrong ones (3..10 px off) on a right prediction lay 0.46..0.99 radii off it (seed
// 3, frame 86: a marker 63 % visible matched at 0.78, 8 px off; its fit was fused with the match
// at the look's 0.4 px, and coasting from there the marker was lost for 36 frames). A strong
// match far from the prediction is left alone: that is a turn.
// A correlation threshold alone (0.9) also refused the right weak matches of seed 2019 and lost
// a marker there; a threshold in prediction sigmas did not separate either (the manoeuvre
// adaptation had widened seed 3's prediction to 3.5 px, the wrong match at 2.3 sigmas, right ones
// up to 3.4). Chosen among 0.3, 0.4, 0.5, 0.7 and 1.0 on those seeds: 0.7 and 1.0 kept seed 3's
// match at 0.61 radii; 0.3 and 0.4 also refused weak matches at 0.3..0.48 radii on the first
// frames of new markers, whose prediction has no velocity yet.
constexpr double kMaxWeakLookOffPredictionRadii = 0.5;

// A detection within this relative radius change of the filtered radius is a whole disc (the
// same bound below which MeasurementOf does not inflate its sigma).
constexpr double kWholeDiscRadiusChange = 0.08;

// Turn-rate estimate (TurnAcceleration): weight of the newest heading change in its fading
// average (0.5 remembers ~2 frames: the estimate follows a change of the arc within a few
// frames and halves a single frame's heading noise), and the largest turn applied per step
// (0.5 rad: 20 px/frame on a 40 px-radius arc; beyond it a heading change is noise or a
// collision, not a turn).
constexpr double kTurnRateWeight = 0.5;
// A turn rate is applied only when the turn it gives per step exceeds this many sigmas of the
// velocity's heading when it was measured (below, it is not told from a straight path).
constexpr double kTurnSignificanceSigmas = 1.0;
constexpr double kMaxTurnPerStepRad = 0.5;

// Two markers' measured discs closer than this share of the sum of their radii overlap so
// much that one hides a good part of the other (ResolveOverlappingMeasurements). Not 1: markers
// worn side by side nearly touch (on the occlusion preset two of them stay at 0.93..1.03 of
// their radii's sum for seconds, both whole), and measurements are noisy by a pixel or two.
constexpr double kHidingOverlap = 0.75;

// A marker whose disc comes within this many times the sum of its and another marker's radii
// of the other's is measured with the other's rim and look in its rays and window (a crossing,
// before the hidden one is hidden enough for ResolveOverlappingMeasurements to drop it): the
// fit and the look shift are pulled towards the other marker, across the motion. Measured on
// the fast preset: a marker 20 px from another (radii 12 + 12) was fitted 1.3 px off across its
// motion; the turn rate those fits set (0.17 rad/frame against the orbit's 0.15) carried its
// coast behind the other 14 px off in 5 frames. Such a measurement updates the filter but not
// the turn rate (UpdateTurnRate).
constexpr double kNeighbourBiasRadii = 1.25;

// A dim marker's fit on a short arc (MeasurementOf). On a dim frame the dark limb of a ball
// sinks into the background and the rays there find no rim: what is fitted is the lit cap,
// pulled towards the light by the shading, by more than the residual of its points shows; and
// with so few rays the fitted radius is mostly the refiner's radius prior, i.e. the filter's
// own radius handed back, so as a radius measurement it carries little news. Measured over
// the presets' accepted fits (H.264, whole discs in view): rims below kDimRimContrastGray
// (RimStepOf) are off by 0.6..0.8 px median and 0.4..0.6 px in radius, against 0.25 and
// 0.13 px for brighter, well-supported ones, at similar residuals (0.4 vs 0.3 px). On the
// brightness preset a fit on 31 % of the rays at gain 0.16, 3 px towards the light, was
// trusted at its 0.4 px residual; the velocity it set carried the prediction away while the
// marker was too dim to be fitted (a failure), and later fits of the lit cap shrank the
// filtered radius by 25 % within 12 frames (1-3 px off for 30 frames).
constexpr double kWellSupportedEdgeShare = 0.7;  // share of rays from which the arc is whole
constexpr double kDimRimContrastGray = 45.0;     // gray levels, rim step below which it is dim
// A ball brighter than its surround whose inner disc (DiscMean, gray levels) is darker than
// this is dim too, whatever its rim step: it is underexposed (IsDim). Why: the fit's weakest arc is
// the shaded limb, lit by the ambient light alone (a fraction of the lit side's level), and its
// step to the background is a fixed share of the disc's level for a given light and background, so
// it fades with the exposure, into the sensor's noise and the codec's quantisation of dark
// blocks, long before the mean rim step (dominated by the lit side) does. Measured over the
// fits of all presets on seeds 7, 11 and 2019 with a rim step >= kDimRimContrastGray (H.264,
// whole discs): those with a disc mean below 95 gray levels are within 1 px of the truth on
// 72..77 % of the frames, 95..100 on 91 %, 100..115 on 98..99 %. The same scene at half its
// exposure (brightness preset, seed 7, gain 0.45..0.65: rim steps of 50..60) gave fits 1..2 px
// towards the light and 1..1.8 px small on three of six markers for ~20 frames, while at gain
// 1 (athlete preset) those markers' fits were within 0.5 px.
constexpr double kDimDiscGray = 100.0;

// A dim marker's fit is biased, and consistently so (kDimRimContrastGray): its dark limb sinks
// into the background, and on a dark, noisy frame the codec flattens what is left of it and
// smears the lit rim outward. Measured on the lowlight preset (H.264), fits from the true
// circle: 1.2..1.7 px towards the light, r -0.6..-0.75 px, for two of six markers on every
// frame; without the codec, none is off by 1 px. The filter follows such a bias (it is the
// same on every frame), whatever sigma the fit is given. The marker's look does not: on the
// same frames its look at frame 0, matched by normalised cross-correlation, finds every marker
// within 1 px on 99..100 % of the frames (a sphere under the same light looks the same
// wherever it is, and the correlation ignores gain and offset). So a dim marker's position is
// measured by that match, and the fit keeps only a loose say (kDimFitSigmaRadii).
// Largest |ln(r / r_anchor)| at which the anchor's look is still matched. A sphere's look
// scales about its centre, so a scaled look still peaks there, only lower
// (kMinAnchorCorrelation refuses what has changed too much); the filter's radius of a dim
// marker itself runs 5..10 % small (its fits' bias).
constexpr double kMaxAnchorScaleLogRatio = 0.2;
// Correlation below which the anchor's look is not the marker's whole look: on the lowlight
// preset's noisy frames the whole marker matches at 0.85..0.99 (median 0.95); a marker 30 %
// visible behind an occluder matched its look at 0.71, 2.5 px off.
constexpr double kMinAnchorCorrelation = 0.8;
// px: how far beyond the position's 3 sigma the anchor's look is searched for.
constexpr double kAnchorSearchMarginPx = 2.0;
// Floor of a dim fit's position sigma, as a share of its radius, while the anchor's look is
// matched: about its bias (2 px on 11 px markers).
constexpr double kDimFitSigmaRadii = 0.15;
// A smeared marker's position is measured by its anchor's look too, while it travels at most
// this many radii per frame. Why: a circle fitted to a smeared disc rests on its leading and
// trailing rims, ramps whose crossing moves with the shading and the background behind them
// (on the exits preset, H.264, markers at 8..12 px/frame: fits 0.84 px sd along the motion
// and 0.72 px across it, with per-marker biases of 0.5..0.7 px that the filter follows; the
// frame-to-frame look inherits the filtered error; on the fast preset, 18..24 px/frame, fits
// are 1.7..2.2 px off median, 1.9..2.6 px sd along the motion). A straight smear is symmetric
// about the mid-exposure centre, in the anchor's look and in this frame alike, so their
// correlation still peaks at the centre whatever the two smears' lengths and directions (the
// anchor's match there: 0.19 px sd across the motion). This holds on the fast preset's arcs
// too (1.2..2.7 radii a frame, orbits of 70..170 px: the smear's sagitta is a few tenths of a
// pixel): its anchor matches are 0.27 / 0.60 / 1.13 px off median on seeds 7 / 2019 / 11,
// against 0.32 / 0.66 / 1.11 px for the frame-to-frame look, and with them the three seeds'
// P@2 went from 0.951 / 0.879 / 0.897 to 0.992 / 0.976 / 0.947. (An earlier bound of 1.2 radii a
// frame rested on matches 1.2..2.3 px off there, measured while the renderer drew frame 0,
// where the anchor is taken, 1.3..1.5 px ahead of its truth.) The bound that remains is the
// anchor's square itself (a radius each side of the centre, StoreAnchor): the smear, at most a
// frame's travel (exposure <= frame interval), must stay shorter than about the disc's diameter at
// a typical half-frame shutter for the square to hold the streak's round ends; a longer
// streak's middle defines no position along the motion.
constexpr double kMaxAnchorTravelRadii = 3.0;
// A smeared marker's anchor is matched again over the disc inside its square only, this
// share of the square's half side, and that match replaces the square's when the two differ
// by more than kAnchorDiscDisagreementPx. Why: the square's corners and the blurred rim show
// the background where the anchor was taken, and a shaded ball against another background
// matches best off its centre, along the light (fast preset, seed 11: on a 70 px orbit, the
// square's matches 1.5..2 px off, all one way, wherever the marker was far from where its
// anchor was taken, and within 0.2 px where it came back there; the fits and the
// frame-to-frame look, chained to the fused estimate, followed). The inner disc is the ball
// alone (0.85: inside the rim's blur). Its match is coarser where the background does not
// pull (seed 7: 0.66 px sd along the motion, against 0.35 px for the square), so it is taken
// only beyond that scatter: seed 11's P@1 went from 0.49 to 0.80, seed 2019's from 0.68 to
// 0.88, seed 7's stayed at 0.97 (0.96 with the disc's match always taken).
constexpr double kAnchorDiscShare = 0.85;
constexpr double kAnchorDiscDisagreementPx = 0.7;
// Integer shifts searched each side of the square's match for the disc's match.
constexpr int kAnchorDiscReachPx = 3;
// Correlation at which the match of a marker's last look shows the whole marker: a wholly
// visible marker matches at 0.9..1.0 frame to frame, one 30 % hidden at ~0.7
// (kMinAnchorCorrelation).
constexpr double kWholeLookCorrelation = 0.9;
// Sigmas (of a fit and a look match together) beyond which a whole-size fit and a strong match
// of the marker's whole last look disagree: 3, the usual bound for two measurements of one
// point (0.3 % of agreeing pairs beyond it for Gaussian errors), not tuned on a score.
constexpr double kFitLookDisagreementSigmas = 3.0;
// Correlation from which a candidate's disc, compared pixel for pixel with the same place in the
// frame on which a marker that left the frame was lost, shows what was already there with the
// marker gone: scenery (a bolt, a ball lying there), not the marker coming back (InViewWhileOut).
// An unchanged patch correlates with itself as far as its noise allows (a ball of 25..60 gray
// levels' contrast under 2..5 of noise: > 0.9); the marker's own disc covers what was there.
// Measured on 34 exits clips (seeds 2019, 7, 11, 3, 42, 101, 202, 303, 5, 13, 21, 99, 17, 23, 77
// and re-encodings at crf 18..30): every disc the marker came back as correlated at -0.2..0.70
// (101 candidates); the four still discs that were taken for a returning marker there (exits
// 42r, 17 and two re-encodings of 17) at 0.96..0.998. 0.8 lies between the two, not tuned on a
// score.
constexpr double kSceneryCorrelation = 0.8;
// Fewest pixels of a disc in view for InViewWhileOut to judge it (a disc cut by the border
// shows fewer): below, one correlation is noise.
constexpr int kMinSceneryPixels = 20;
// Share of blur_speed_px_per_frame below which a fast marker counts as slow again (IsFast):
// the filtered speed of a marker moving steadily is noisy by a few percent frame to frame.
constexpr double kLeaveFastSpeedShare = 0.8;
// AnchorScaleAt's scales: kAnchorScaleSteps each side of the filter's, kAnchorScaleStep apart
// in ln s (a dim marker's filtered radius has been seen 10..20 % off, kMaxAnchorScaleLogRatio).
constexpr int kAnchorScaleSteps = 4;
constexpr double kAnchorScaleStep = 0.05;
// 1-sigma of AnchorScaleAt's radius, as a share of the radius.
constexpr double kAnchorScaleSigmaRadii = 0.05;

// A fit that holds only part of its rim (edge support below kWellSupportedEdgeShare) of a
// sharp, bright marker is also measured by the marker's first look (Track::first_look_offsets),
// matched at its position and scale (FirstLookMatch). Why: where the shaded limb meets a
// background or a shadow as dark, only the lit arc has edges, and an arc of half a rim fixes
// the centre only as well as the radius is known; the refiner takes the radius from its prior,
// the filter's radius, which follows those very fits. On the approach preset (a ball growing
// from 7 to 42 px) fits on 50..70 % of the rim came out 0.4..1.7 px small and 1..2.3 px towards
// the light for 80 frames (seed 11); over seeds 7, 11 and 2019 such fits were 0.34..0.80 px off
// median, while the ball's look on frame 0, scaled and shifted for the best correlation, was
// 0.25 / 0.22 / 0.36 px off median (within 1 px on 99.6 / 99.6 / 92.9 % of the frames; it errs
// towards the light at the largest scales, where the fits hold their whole rim and are not
// replaced by it). A sphere under the same light looks the same at any size and place, and the
// correlation ignores gain and offset; the look is kept from the first frame, where the marker
// is known best, not renewed from later estimates: the anchor (StoreAnchor), renewed from the
// filter's circle, had taken on the fits' bias by frame 60. Approach P@1 0.829 / 0.713 / 0.975
// -> 1.000 / 0.996 / 0.979 (seeds 7 / 11 / 2019). Its match is trusted as a look match
// (kLookPositionSigmaPx per unit of scale, kFirstLookSigmaPerScale, and kAnchorScaleSigmaRadii
// for its radius; 0.2..0.4 px and 0.03..0.1 r
// gave P@1 0.96..1.00 there) when it correlates as a whole marker does (kWholeLookCorrelation),
// and the partial fit keeps a say as loose as its bias (kPartialArcFitSigmaRadii). A marker
// 10..20 % behind an occluder still matches at 0.93..0.99 (occlusion preset), 0.5..1.5 px off.
// Samples of the first look's disc at most (a cost bound: a larger disc is sampled on a
// coarser grid; a marker of 7 px radius has ~150 pixels). 80 samples cost approach seeds 2019
// and 42 P@1 0.03..0.04 against 160.
constexpr int kFirstLookMaxSamples = 160;
// The first look is centred on the circle the marker was started on. Init's circle is taken as
// the marker (as for its anchor); an automatic acquisition's is an estimate, 1.5..1.6 px off for
// two of the sample's six markers. Matched later, the look finds where that circle's pixels
// went, so the start's error stays in every match (sample-auto P@1 0.934 -> 0.689 when an
// acquired marker's look was trusted from its start). An acquired marker's look is therefore
// first matched on its well-supported fits (whole rim, bright, sharp, refined, clear of other
// markers: CalibrateFirstLook), kFirstLookCalibrationSamples of them; their offsets must agree
// within kFirstLookMaxOffsetSpreadRadii (median distance from their median, as a share of the
// look's radius), or they are dropped and measured again; once they agree, the look is shifted
// and scaled by their medians, and used from then on. 5, 9, 15 and 21 samples gave sample-auto
// P@1 / median 0.937 / 0.442, 0.943 / 0.417, 0.937 / 0.409, 0.942 / 0.404 (main 0.934 / 0.422):
// the median of more fits is the steadier offset.
constexpr int kFirstLookCalibrationSamples = 21;
// The velocity a coast starts on (CoastVelocity): the least-squares slope of the centres of the
// marker's last bright, whole, well-supported fits (where StoreAnchor runs), at least
// kMinCoastVelocityFits and at most kCoastVelocityFits of them, all within kCoastVelocitySpanS
// of the newest, which is itself at most kCoastVelocitySpanS old when the coast starts.
// Why not the filter's velocity: the partial fits of a marker going behind an occluder slide
// with its edge (2.2-5.6 px off, 0.5-1.6 px small) and leave the velocity 0.7-1.5 px/frame off;
// coasted 16-32 frames at 240 fps, the prediction ended 13-54 px from the marker coming out,
// which was then not taken back for 1-5 frames (occlusion, seed 303 and seed 11 re-encoded: 9
// failure events). Nor the filter's velocity at the last whole fit: one frame's estimate, it
// was 0.45 px/frame off on occlusion seed 42, marker 2 (slope: 0.03 px/frame off).
// kCoastVelocitySpanS was chosen between 0.1 s and 0.05 s on 15 occlusion clips (seeds 2019, 7,
// 11, 3, 42, 5, 13, 21, 99, 101, 202, 303 and 11, 3, 42 re-encoded at crf 23): at 0.1 s the
// slope also set coasts begun 13-21 frames after the last whole fit (a marker turning: occlusion
// seed 99, marker 5, slope 0.8 px/frame against 2.5 of the filter), and two hidden markers'
// right predictions passed over a neighbour coming out (2 identity switches, seeds 202 and
// 303); at 0.05 s failure events 20 -> 13 and 0 identity switches.
constexpr int kCoastVelocityFits = 12;
constexpr int kMinCoastVelocityFits = 4;
constexpr double kCoastVelocitySpanS = 0.05;
// px: the largest rms distance of those fits from their line for which the slope is used: a
// marker that turns or changes speed over the window is not on one, and its slope is its
// velocity in the window's middle, not at its end. Without it, athlete seed 21 marker 5 (an arm
// turning, 80 % visible) coasted on a slope 2 px/frame off and was not measured for 12 frames
// (P@1 0.995 -> 0.984, 1 failure event), and the README's sample (automatic acquisition) got 1
// failure event. Chosen between 0.3 and 0.6 px (athlete seed 21: 0.995 and 0.991; the
// occlusion clips' 13 failure events either way): whole fits are 0.1..0.3 px off.
constexpr double kMaxCoastVelocityResidualPx = 0.3;
constexpr double kFirstLookMaxOffsetSpreadRadii = 0.05;
// A calibrated look (or Init's) is still matched on every well-supported fit, and refused while
// it keeps disagreeing with them by more than this (CalibrateFirstLook; only from
// FirstLookAgreement::kMinSamples such fits on, as one fit can itself be off): a start's offset
// grows with the marker's scale in every match. On the approach preset from the truth such matches
// were 0.3..1.3 px from the fits on average per 6 px of radius (at most 1.85 px, seeds 11, 42,
// 99, 2019); from Init 1 px off the truth (seed 7), 1.6 px at r 6..12 and 2.7..3 px beyond.
// Chosen among 2.0 and 1.5 px: from Init 1 px off, approach seeds 7, 11, 2019, 42, the median
// error over the last 120 frames was 0.33 / 0.30 / 0.25 / 1.25 px with 2.0, 0.23 / 0.30 / 0.20
// / 0.32 with 1.5 (main 0.23 / 0.30 / 0.18 / 0.32; 1.64 / 0.30 / 1.99 / 1.72 trusting the look
// for good), from the truth the same within 0.01 P@1. Correcting the look by their running
// mean instead (weighted by the squared scale) took approach seed 42 P@1 0.917 -> 0.592: the
// fits' own bias changes with scale and light.
constexpr double kMaxFirstLookDisagreementPx = 1.5;
// A marker partly behind an occluder still matches its whole first look at 0.91..0.97, 0.5..4 px
// off (the search slides the look off the hidden part), and such matches set the velocity it
// coasted on behind the occluder (occlusion preset, seeds 2019, 7, 11, 3, 42, 5, 13, 21, 99:
// failure events 10 without first looks, 16 with them). The hidden part does not follow the
// look's gain and offset: the worst quarter's residual (FirstLookWorstQuadrantResidual) of
// the matches of whole markers was at most 0.31 (approach seeds 7, 11, 2019, 42, 99 and
// occlusion's whole markers, ~4000 matches); of the matches 0.7 px or more off on partly hidden
// markers it was 0.35..0.66 for most (0.18..0.35 for a third). 0.35 (chosen among 0.30 and
// 0.35, which gave the same failures) brought the occlusion failures back to 10.
constexpr double kMaxFirstLookQuadrantResidual = 0.35;
// The match (FirstLookMatch) is a Gauss-Newton fit of centre, ln scale, gain and offset:
// at most kFirstLookMaxIterations steps, each at most kFirstLookMaxStepPx and
// kFirstLookMaxLogStep (the linearisation holds within about the image's blur), until a step
// is below kFirstLookConvergedPx; it may move at most a radius and kMaxAnchorScaleLogRatio from
// where it starts (farther, the prediction was no guide). It replaced a pattern search (steps
// from 1 px and 0.04 in ln s halved down to 1/8 px) that scored ~30 discs a match: tracking
// thread on the sample from truth 2621 M instructions with it, 1979 M with this (main 2030 M);
// approach P@1 within 0.004 of it on seeds 7, 11, 2019, 99.
constexpr int kFirstLookMaxIterations = 6;
constexpr double kFirstLookMaxStepPx = 0.5;
constexpr double kFirstLookMaxLogStep = 0.05;
constexpr double kFirstLookConvergedPx = 0.02;
// Gray level from which a pixel counts as saturated (a few levels below 255 for the codec's
// error). A saturated disc is not a gain and offset away from a look of the marker, so neither
// is taken as the first look nor matched to it. Measured on the brightness preset (gain rising
// to 2.3, highlights clipping), seed 11, while first looks were still taken on dim starts too:
// P@1 0.922 with saturated discs matched, 0.989 without (0.992 before first looks).
constexpr double kSaturatedGray = 250.0;
// Floor of such a partial fit's position and radius sigma, as a share of its radius: about its
// bias (on the approach preset 0.1..0.2 r at r 9..12 px). 0.1, 0.15 and 0.25 gave the same
// P@1 within 0.01 on approach seeds 7, 11 and 2019 (with the match trusted to 0.3 px).
constexpr double kPartialArcFitSigmaRadii = 0.15;
// px: that floor's ceiling. Why: a partial arc's centre is off by about its radius's error
// (along the arc's axis), and that error comes from where the blur and the shading put the lit
// rim, a few tenths of a pixel whatever the marker's size, so the fit's error does not grow
// with the radius as the floor above does. Measured on approach seeds 2019, 7, 11, 3, 5, 13,
// 21, 42, 99 (fits on < 70 % of the rim, from main's runs): 0.40..0.86 px off median at r < 14
// px, 0.12..0.37 px at r >= 14 px on every seed, while the first look's match grew from
// 0.12..0.32 px to 0.37..1.21 px (kFirstLookSigmaPerScale). Beyond r = 10 px the floor stays
// at 1.5 px, once the marker has grown past its first size. Chosen among 1.0, 1.5 and 2.0 px on
// those nine seeds: P@1 mean 0.995 / 0.996 / 0.996 (main 0.984), median 0.227 / 0.226 / 0.235 px
// (main 0.248); 1.0 px cost seeds 7, 21 and 99 0.02..0.04 px of median at r < 14 px (the fit
// trusted more where it errs most).
constexpr double kMaxPartialArcFitSigmaPx = 1.5;
// The first look's match is a match on the look's own pixel grid, taken where the marker had
// radius first_look_r: matched at scale s = r / first_look_r its error in this frame's pixels
// is s times its error there, and more, as the look's blur (a fixed PSF at the first scale)
// is s times the frame's (the lit rim's blurred band, s times too wide, pulls the match
// towards the light). So its position sigma is kLookPositionSigmaPx per unit of scale beyond
// 1. Measured on the same nine seeds: the match's error at r < 10 px (s ~1.2) 0.12..0.32 px
// median, at r >= 28 px (s ~4.7) 0.37..1.21 px: about proportional to s. Trusted at
// kLookPositionSigmaPx at any scale, the match outweighed fits 3..5 times closer to the truth
// at large scales (approach seed 42: 1.15 px off median at r >= 28 px, P@1 0.925).
constexpr double kFirstLookSigmaPerScale = kLookPositionSigmaPx;
// Fits whose rim blur measures the first look's (Track::look_blur_sigma_px).
constexpr int kLookBlurFits = 8;

double Distance(const Circle& a, const Circle& b) { return std::hypot(a.cx - b.cx, a.cy - b.cy); }

// px beyond a marker's radius that its pixels reach (Init's overlap test, DiscReachesSquare):
// the rim's blur, 0.6..1.5 px sigma on the presets' fits (CircleRefiner's edge width), at about
// two sigmas.
constexpr double kDiscBlurReachPx = 2.0;

// The gray look square of circle `c` (anchors and last looks): side 2 r + 1 px, at least 5,
// around the rounded centre.
cv::Rect GraySquareAround(const Circle& c) {
  const int half = std::max(2, static_cast<int>(std::lround(c.r)));
  return cv::Rect(static_cast<int>(std::lround(c.cx)) - half,
                  static_cast<int>(std::lround(c.cy)) - half, 2 * half + 1, 2 * half + 1);
}

// Whether the disc of `other` (with its blur, kDiscBlurReachPx) reaches into `square`'s pixels.
bool DiscReachesSquare(const Circle& other, const cv::Rect& square) {
  const double half_width = 0.5 * square.width, half_height = 0.5 * square.height;
  const double dx = std::max(std::abs(other.cx - (square.x + half_width - 0.5)) - half_width, 0.0);
  const double dy =
      std::max(std::abs(other.cy - (square.y + half_height - 0.5)) - half_height, 0.0);
  return std::hypot(dx, dy) < other.r + kDiscBlurReachPx;
}

// Variance of the gray levels of 8-bit `image` over `rect` (inside it).
double GrayVariance(const cv::Mat& image, const cv::Rect& rect) {
  double sum = 0.0, squares = 0.0;
  for (int y = rect.y; y < rect.y + rect.height; ++y) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(y);
    for (int x = rect.x; x < rect.x + rect.width; ++x) {
      sum += row[x];
      squares += static_cast<double>(row[x]) * row[x];
    }
  }
  const double n = std::max(1.0, static_cast<double>(rect.area()));
  const double mean = sum / n;
  return std::max(squares / n - mean * mean, 0.0);
}

bool CircleInside(const Circle& c, const cv::Size& size) {
  return std::isfinite(c.cx) && std::isfinite(c.cy) && std::isfinite(c.r) && c.r > 0 && c.cx >= 0 &&
         c.cy >= 0 && c.cx <= size.width - 1 && c.cy <= size.height - 1;
}

// Square search window of half-size `half` around (cx, cy), clipped to the frame.
cv::Rect SearchWindow(double cx, double cy, double half, const cv::Size& size) {
  const int x0 = std::max(0, static_cast<int>(std::floor(cx - half)));
  const int y0 = std::max(0, static_cast<int>(std::floor(cy - half)));
  const int x1 = std::min(size.width, static_cast<int>(std::ceil(cx + half)) + 1);
  const int y1 = std::min(size.height, static_cast<int>(std::ceil(cy + half)) + 1);
  if (x1 <= x0 || y1 <= y0) return {};
  return {x0, y0, x1 - x0, y1 - y0};
}

// A search window wider than this many radii on each side of its centre (a coasting marker's
// window grows with the coast, a lost one's with the time since the loss) runs Hough only for
// the radii the marker can show. Why: cv::HoughCircles' radius estimation pairs every centre
// with the edge points up to max_radius away; in a 321x321 window of the athlete sample it
// took ~230 ms for radii 4..60 px and ~3 ms for 6..14 px (same window, same thresholds). The
// engine refuses other radii anyway (MeasurementCost, Reacquire), and the candidates are
// refined at full resolution as before.
constexpr double kWideSearchRadii = 4.0;
// Marker radii are grouped in geometric bands of this ratio (one detector per band).
constexpr double kRadiusBandRatio = 1.25;
// Margin on the radius a Hough circle may show beyond the radius the refined disc may have
// (its coarse accumulator radius, a partial disc's arc).
constexpr double kHoughRadiusMargin = 0.15;

// Rays on which a candidate's rim step is sampled for acquisition (RimStepOf).
constexpr int kRimRays = 32;
// Share of the rim rays a ball steps the same way on (brighter or darker than its
// surround). Below it a candidate is not a ball's whole rim and does not set the reference
// contrast; measured on the athlete sample, balls give 0.75..1, circles assembled from a
// wheel's spokes and rim 0.35..0.65.
constexpr double kMinBallPolarity = 0.7;
// A circle inside a ball's disc and up to this many times smaller is a part of that ball
// (its highlight, its terminator), not another marker: markers do not overlap in view.
constexpr double kMaxPartRadiusRatio = 2.5;

// Bilinear sample of an 8-bit gray image, or -1 outside it. Always inlined, as
// SampleGrayAndGradient below: its callers sum over hundreds of samples, and a call in those
// loops stores and reloads their running sums around every sample.
[[gnu::always_inline]] inline double SampleGray(const cv::Mat& gray, double x, double y) {
  // Negative (or NaN) coordinates are outside; from 0 up the cast truncates as floor would.
  if (!(x >= 0 && y >= 0)) return -1.0;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  if (x0 + 1 >= gray.cols || y0 + 1 >= gray.rows) return -1.0;
  const double fx = x - x0, fy = y - y0;
  const unsigned char* r0 = gray.ptr<unsigned char>(y0);
  const unsigned char* r1 = gray.ptr<unsigned char>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) +
         fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

// The bilinear value of `gray` at (x, y) and its x and y derivatives (of the same bilinear
// patch); false outside the image, as SampleGray. Always inlined: out of line, the call in
// FirstLookMatch's loop over a look's samples made it store and reload its running sums
// around every sample (every vector register is the caller's to save).
[[gnu::always_inline]] inline bool SampleGrayAndGradient(const cv::Mat& gray, double x, double y,
                                                         double* value, double* gx, double* gy) {
  if (!(x >= 0 && y >= 0)) return false;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  if (x0 + 1 >= gray.cols || y0 + 1 >= gray.rows) return false;
  const double fx = x - x0, fy = y - y0;
  const unsigned char* r0 = gray.ptr<unsigned char>(y0);
  const unsigned char* r1 = gray.ptr<unsigned char>(y0 + 1);
  const double top = (1 - fx) * r0[x0] + fx * r0[x0 + 1];
  const double bottom = (1 - fx) * r1[x0] + fx * r1[x0 + 1];
  *value = (1 - fy) * top + fy * bottom;
  *gx = (1 - fy) * (r0[x0 + 1] - r0[x0]) + fy * (r1[x0 + 1] - r1[x0]);
  *gy = bottom - top;
  return true;
}

// SampleGrayAndGradient of `gray` blurred by a Gaussian of about `sigma_px`, from five bilinear
// samples (the point and four at +-d along each axis, equal weights: variance 0.4 d^2 per axis);
// sigma_px <= 0: the point alone.
bool SampleBlurredGrayAndGradient(const cv::Mat& gray, double x, double y, double sigma_px,
                                  double* value, double* gx, double* gy) {
  if (!(sigma_px > 0)) return SampleGrayAndGradient(gray, x, y, value, gx, gy);
  const double d = sigma_px / std::sqrt(0.4);
  constexpr int kTaps = 5;
  const double tap_x[kTaps] = {0.0, -d, d, 0.0, 0.0};
  const double tap_y[kTaps] = {0.0, 0.0, 0.0, -d, d};
  double v_sum = 0.0, gx_sum = 0.0, gy_sum = 0.0;
  for (int k = 0; k < kTaps; ++k) {
    double v = 0.0, tx = 0.0, ty = 0.0;
    if (!SampleGrayAndGradient(gray, x + tap_x[k], y + tap_y[k], &v, &tx, &ty)) return false;
    v_sum += v;
    gx_sum += tx;
    gy_sum += ty;
  }
  *value = v_sum / kTaps;
  *gx = gx_sum / kTaps;
  *gy = gy_sum / kTaps;
  return true;
}

// The step across a circle's rim on kRimRays rays: the disc sampled at 0.55 and 0.7 r, its
// surround at 1.3 and 1.5 r (clear of the blurred rim itself). Why: a ball is a disc of its
// own brightness, so its rim steps the same way (brighter, or darker, than what is around it)
// almost all the way round, whatever the light direction; a circle that Hough assembles from
// other edges (spokes, a wheel's rim, the outline of crossing limbs) steps up on some rays and
// down on others.
struct RimStep {
  double polarity = 0.0;        // 0..1, share of rays stepping the majority's way by a true edge
  double contrast_gray = 0.0;   // gray levels, mean |inside - outside| over the rays
  double mean_step_gray = 0.0;  // gray levels, mean inside - outside (> 0: brighter disc)
};
// The directions of RimStepOf's rays, computed once by the expression it used on every call
// (89 k cos and sin pairs on the athlete sample, 0.5 % of the tracking thread).
struct RimRayDirections {
  std::array<double, kRimRays> cos{}, sin{};
  RimRayDirections() {
    for (int k = 0; k < kRimRays; ++k) {
      const double a = 2.0 * CV_PI * k / kRimRays, ca = std::cos(a), sa = std::sin(a);
      cos[static_cast<std::size_t>(k)] = ca;
      sin[static_cast<std::size_t>(k)] = sa;
    }
  }
};
const RimRayDirections& RimDirections() {
  static const RimRayDirections directions;
  return directions;
}

RimStep RimStepOf(const cv::Mat& gray, const Circle& c, double min_step_gray) {
  int up = 0, down = 0, rays = 0;
  double contrast = 0.0, signed_sum = 0.0;
  const RimRayDirections& directions = RimDirections();
  for (int k = 0; k < kRimRays; ++k) {
    const double ca = directions.cos[static_cast<std::size_t>(k)];
    const double sa = directions.sin[static_cast<std::size_t>(k)];
    const double in1 = SampleGray(gray, c.cx + 0.55 * c.r * ca, c.cy + 0.55 * c.r * sa);
    const double in2 = SampleGray(gray, c.cx + 0.7 * c.r * ca, c.cy + 0.7 * c.r * sa);
    const double out1 = SampleGray(gray, c.cx + 1.3 * c.r * ca, c.cy + 1.3 * c.r * sa);
    const double out2 = SampleGray(gray, c.cx + 1.5 * c.r * ca, c.cy + 1.5 * c.r * sa);
    if (in1 < 0 || in2 < 0 || out1 < 0 || out2 < 0) continue;
    const double step = 0.5 * (in1 + in2) - 0.5 * (out1 + out2);
    ++rays;
    contrast += std::abs(step);
    signed_sum += step;
    if (step >= min_step_gray) ++up;
    if (step <= -min_step_gray) ++down;
  }
  RimStep r;
  if (rays == 0) return r;
  r.polarity = static_cast<double>(std::max(up, down)) / rays;
  r.contrast_gray = contrast / rays;
  r.mean_step_gray = signed_sum / rays;
  return r;
}

}  // namespace

void Engine::Options::Validate() const {
  detection.Validate();
  tracking.Validate();
  filter.Validate();
  if (max_markers < 1 || max_markers > 64)
    throw std::invalid_argument(Describe("max_markers", max_markers, "in 1..64"));
  if (!(search_sigmas > 0))
    throw std::invalid_argument(Describe("search_sigmas", search_sigmas, "> 0"));
  if (!(search_radius_scale >= 1))
    throw std::invalid_argument(Describe("search_radius_scale", search_radius_scale, ">= 1"));
  if (!(max_search_half_px > 0))
    throw std::invalid_argument(Describe("max_search_half_px", max_search_half_px, "> 0"));
  if (!(max_coast_s >= 0))
    throw std::invalid_argument(Describe("max_coast_s", max_coast_s, ">= 0 s"));
  if (!(min_detection_score >= 0 && min_detection_score <= 1))
    throw std::invalid_argument(Describe("min_detection_score", min_detection_score, "in 0..1"));
  if (!(appearance_tolerance >= 0))
    throw std::invalid_argument(Describe("appearance_tolerance", appearance_tolerance, ">= 0"));
  if (!(min_appearance_tolerance >= 0))
    throw std::invalid_argument(
        Describe("min_appearance_tolerance", min_appearance_tolerance, ">= 0 gray levels"));
  if (!(coast_drift_px_s > 0))
    throw std::invalid_argument(Describe("coast_drift_px_s", coast_drift_px_s, "> 0 px/s"));
  if (!(max_radius_change > 0))
    throw std::invalid_argument(Describe("max_radius_change", max_radius_change, "> 0"));
  if (!(min_position_sigma_px > 0))
    throw std::invalid_argument(Describe("min_position_sigma_px", min_position_sigma_px, "> 0 px"));
  if (!(blur_speed_px_per_frame > 0))
    throw std::invalid_argument(
        Describe("blur_speed_px_per_frame", blur_speed_px_per_frame, "> 0 px/frame"));
  if (!(blur_max_edge_sigma_px > 0 && blur_max_edge_sigma_px <= 10))
    throw std::invalid_argument(
        Describe("blur_max_edge_sigma_px", blur_max_edge_sigma_px, "in (0, 10] px"));
  if (!(look_prior_sigma_radii > 0))
    throw std::invalid_argument(Describe("look_prior_sigma_radii", look_prior_sigma_radii, "> 0"));
  if (!(turn_min_speed_px_per_frame > 0))
    throw std::invalid_argument(
        Describe("turn_min_speed_px_per_frame", turn_min_speed_px_per_frame, "> 0 px/frame"));
  if (full_frame_search_interval < 1)
    throw std::invalid_argument(
        Describe("full_frame_search_interval", full_frame_search_interval, ">= 1"));
  if (!(min_inside_fraction >= 0 && min_inside_fraction <= 1))
    throw std::invalid_argument(Describe("min_inside_fraction", min_inside_fraction, "in 0..1"));
  if (!(reacquire_speed_px_s > 0))
    throw std::invalid_argument(Describe("reacquire_speed_px_s", reacquire_speed_px_s, "> 0 px/s"));
  if (!(max_reacquire_distance_px > 0))
    throw std::invalid_argument(
        Describe("max_reacquire_distance_px", max_reacquire_distance_px, "> 0 px"));
  if (!(min_reacquire_score >= 0 && min_reacquire_score <= 1))
    throw std::invalid_argument(Describe("min_reacquire_score", min_reacquire_score, "in 0..1"));
  if (!(max_reacquire_radius_log_ratio > 0))
    throw std::invalid_argument(
        Describe("max_reacquire_radius_log_ratio", max_reacquire_radius_log_ratio, "> 0"));
  if (!(min_whole_disc_radius_ratio >= 0 && min_whole_disc_radius_ratio <= 1))
    throw std::invalid_argument(
        Describe("min_whole_disc_radius_ratio", min_whole_disc_radius_ratio, "in 0..1"));
  if (!(max_radius_log_rate_per_s > 0))
    throw std::invalid_argument(
        Describe("max_radius_log_rate_per_s", max_radius_log_rate_per_s, "> 0 1/s"));
  if (!(acquisition_interval_s > 0))
    throw std::invalid_argument(
        Describe("acquisition_interval_s", acquisition_interval_s, "> 0 s"));
  if (acquisition_tile_px < 32)
    throw std::invalid_argument(Describe("acquisition_tile_px", acquisition_tile_px, ">= 32 px"));
  if (!(acquisition_contrast_ratio >= 0 && acquisition_contrast_ratio <= 1))
    throw std::invalid_argument(
        Describe("acquisition_contrast_ratio", acquisition_contrast_ratio, "in 0..1"));
  if (!(acquisition_radius_log_sigma > 0))
    throw std::invalid_argument(
        Describe("acquisition_radius_log_sigma", acquisition_radius_log_sigma, "> 0"));
  if (!(min_separation_radii > 0))
    throw std::invalid_argument(Describe("min_separation_radii", min_separation_radii, "> 0"));
}

struct Engine::Impl {
  struct Track {
    int id = 0;
    KalmanFilter filter;
    MarkerTracker tracker;
    MarkerStatus status = MarkerStatus::kLost;
    double quality = 0.0;
    double last_measured_time_s = 0.0;
    Circle last_measured;
    Circle estimate;           // centre of this frame's search (tracker or prediction)
    Circle lost_anchor;        // where a lost marker is searched for
    double appearance = -1.0;  // running mean of inner-disc gray / FrameLevel; -1 = unknown
    double lost_since_s = 0.0;
    cv::Rect search;                   // this frame's ROI
    std::optional<Circle> look_match;  // this frame's MatchLastLook result, if it ran and found
    cv::Mat look;          // gray square of side 2 r + 1 around look_centre, last measured frame
    cv::Mat look_storage;  // look's pixels (see internal::ScratchMat: the side follows r)
    Circle look_centre;    // the filtered circle on that frame
    double look_contrast = 0.0;  // gray levels, standard deviation of `look`
    double look_correlation = 0.0;
    // This frame's evidence of how much of the marker shows: its look match's correlation,
    // 0 when the look was searched for and not found (or found on another marker), -1 when
    // it was not searched for.
    double look_visibility = -1.0;
    // The look match is finer than this frame's fit (a smeared disc) and is fused with it;
    // otherwise it only seeds the fit, or stands in for a missing one.
    bool look_is_fine = false;
    bool was_fast = false;  // IsFast as of the last frame's estimate (its hysteresis)
    // The marker's look where its position was known well (Init's circle, or a bright, whole
    // fit): a dim marker's fits are biased (DimAnchorMeasurement), and a match of this look
    // is not, nor does it drift like a chain of frame-to-frame matches.
    cv::Mat anchor_look;          // gray square of side 2 r + 1 around anchor_centre
    cv::Mat anchor_look_storage;  // anchor_look's pixels
    Circle anchor_centre;
    // Another marker's disc overlapped this one's where the anchor was taken (Init's circles
    // overlapping): the anchor is not used until taken again clear of the others
    // (RetakeSharedAnchor).
    bool anchor_shared = false;
    // The marker's look on the first frame it was started on (Init's circle, or the circle it
    // was acquired on), kept for the marker's life: its disc's pixels as offsets from its
    // centre (px) and their gray levels, on a grid of at most kFirstLookMaxSamples
    // (FirstLookMatch). Empty until a start whose disc lies inside the frame.
    std::vector<cv::Point2d> first_look_offsets;
    std::vector<double> first_look_values;
    double first_look_r = 0.0;  // px, the radius of that first circle
    // px, the camera's blur around the first look: the mean rim blur (CircleCandidate::
    // edge_sigma_px) of the marker's first kLookBlurFits refined fits after it was taken
    // (LookBlurMatchSigmaPx); look_blur_fits counts them.
    double look_blur_sigma_px = 0.0;
    int look_blur_fits = 0;
    // The first look was taken on a dim start (IsDim): it is a measurement only where the
    // marker is bright (FirstLookMeasurement), and no judge of dim candidates (StartTrack).
    bool first_look_dim = false;
    bool started = false;  // StartTrack has run (the first look is taken on the first start)
    // The first look's offset, measured (CalibrateFirstLook): its matches on the marker's
    // well-supported fits, as (match - fit) centre in the look's own px and ln(match r / fit r).
    // An acquired marker's look is used (FirstLookMeasurement) only once they agree, and is
    // then corrected by their medians (first_look_calibrated, set from the start for Init's
    // markers); from then on it is refused while it disagrees with such fits
    // (first_look_agreement, kMaxFirstLookDisagreementPx).
    std::array<cv::Point2d, kFirstLookCalibrationSamples> first_look_offset_samples{};
    std::array<double, kFirstLookCalibrationSamples> first_look_log_scale_samples{};
    int first_look_sample_count = 0;
    bool first_look_calibrated = false;
    // The distance of the look's matches from well-supported fits once calibrated.
    internal::FirstLookAgreement first_look_agreement;
    RtsSmoother smoother;  // with record_for_smoothing
    std::vector<std::int64_t> recorded_frames;
    std::vector<MarkerStatus> recorded_status;
    std::vector<double> recorded_quality;
    std::vector<std::size_t> recorded_step;  // smoother step holding each recorded frame's state

    // px, the marker's whole-disc radius: learned only from detections of the whole disc, so
    // the partial discs of a marker going behind something or out of the frame do not shrink
    // what a coasting or lost marker is searched for.
    double marker_r = 0.0;
    // rad/s, the marker's turn rate: fading average of the heading change of its filtered
    // velocity between measured frames (TurnAcceleration).
    double turn_rate_rad_s = 0.0;
    Eigen::Vector2d turn_velocity_px_s = Eigen::Vector2d::Zero();  // at the last measurement
    double turn_velocity_time_s = 0.0;
    double turn_heading_sigma_rad = 0.0;  // the velocity's heading sigma at that measurement
    bool has_turn_velocity = false;
    bool left_frame = false;       // lost while its prediction was too far out of the frame
    double lost_speed_px_s = 0.0;  // px/s, its filtered speed when it was lost
    // Whether its last fit showed the whole disc of its size, inside the frame (FindCoastingLook).
    bool last_fit_whole = false;
    // The time (s, x) and fitted centre (px, y and z) of the marker's last kCoastVelocityFits
    // bright, whole, well-supported fits, in a ring whose newest entry is at
    // (whole_fit_count - 1) % kCoastVelocityFits (CoastVelocity).
    std::array<Eigen::Vector3d, kCoastVelocityFits> whole_fits{};
    int whole_fit_count = 0;
    // This frame's candidate for this coasting marker is one that another coasting marker
    // explains about as well (LeaveAmbiguousTakeBacksOut): it coasts on, by fit and by look.
    bool take_back_ambiguous = false;
    // While it is out of the frame (left_frame): the gray frame it was lost on, with the marker
    // gone from view (InViewWhileOut: what is seen there again is scenery). Its pixels are kept
    // across exits (the same size: one allocation, on the first exit).
    cv::Mat scene_while_out;

    Track(int track_id, const Options& o) : id(track_id), filter(o.filter), tracker(o.tracking) {
      // A marker re-acquired mid-run stores its first look then: room for the grid's rounding
      // above kFirstLookMaxSamples keeps that step allocation-free.
      first_look_offsets.reserve(2 * kFirstLookMaxSamples);
      first_look_values.reserve(2 * kFirstLookMaxSamples);
    }
  };

  // A detection of this frame, owned by the marker whose ROI found it.
  struct Candidate {
    CircleCandidate detection;
    int found_by = -1;
    double acquisition_score = 0.0;  // 0..1, RankForAcquisition's ranking
    double rim_contrast_gray = 0.0;  // gray levels, RimStepOf's contrast (acquisition)
    double rim_polarity = 0.0;       // 0..1, RimStepOf's polarity (acquisition)
  };

  explicit Impl(const Options& o)
      : options(o),
        detector(o.detection),
        blur_detector(BlurOptions(o)),
        full_frame_detector(FullFrameOptions(o)),
        acquisition_detector(AcquisitionOptions(o)),
        acquisition_shape_detector(ShapeOnly(AcquisitionOptions(o))),
        signature_mask(o.detection.hsv) {
    const double min_r = std::max(o.detection.hough.min_radius_px, 1.0);
    for (double band_r = min_r; band_r <= o.detection.hough.max_radius_px;
         band_r *= kRadiusBandRatio) {
      ++radius_bands;
    }
    // A coasting marker's radius may change by max_radius_change (MeasurementCost); a lost
    // one's by max_reacquire_radius_log_ratio (Reacquire). Downwards, a marker coming out
    // from behind something shows a partial disc first, whose arc Hough fits with a circle
    // down to about half the marker's (on the occlusion preset, with the bound at 0.8 r the
    // re-emerging marker was proposed one frame later).
    const double coast_lo = 0.5 * (1.0 - std::min(o.max_radius_change, 0.9));
    const double coast_hi = 1.0 + o.max_radius_change;
    const double lost_lo = std::exp(-o.max_reacquire_radius_log_ratio);
    const double lost_hi = std::exp(o.max_reacquire_radius_log_ratio);
    for (int band = 0; band < radius_bands; ++band) {
      const double band_r = min_r * std::pow(kRadiusBandRatio, band);
      band_detectors.emplace_back(std::make_unique<MarkerDetector>(
          BandOptions(detector.options(), band_r, coast_lo, coast_hi)));
      band_detectors.emplace_back(std::make_unique<MarkerDetector>(
          BandOptions(blur_detector.options(), band_r, coast_lo, coast_hi)));
      band_detectors.emplace_back(std::make_unique<MarkerDetector>(
          BandOptions(full_frame_detector.options(), band_r, lost_lo, lost_hi)));
    }
  }

  // `d` with Hough limited to the radii of a marker in the band around `band_r` whose radius
  // may change by the factors lo..hi.
  static MarkerDetector::Options BandOptions(MarkerDetector::Options d, double band_r, double lo,
                                             double hi) {
    const double half_band = std::sqrt(kRadiusBandRatio);
    const double min_px = (1.0 - kHoughRadiusMargin) * (lo * band_r / half_band - 0.75);
    const double max_px = (1.0 + kHoughRadiusMargin) * (hi * band_r * half_band + 0.75);
    d.hough.min_radius_px = std::max(d.hough.min_radius_px, min_px);
    d.hough.max_radius_px = std::clamp(max_px, d.hough.min_radius_px, d.hough.max_radius_px);
    return d;
  }

  // The detector for `window` around a marker of radius `radius_px`: `base` itself, or, when
  // the window is wide (kWideSearchRadii), its twin whose Hough looks only for that marker's
  // radii. `base` is detector, blur_detector or full_frame_detector.
  MarkerDetector* SearchDetector(MarkerDetector* base, const cv::Rect& window, double radius_px) {
    const double half_px = 0.5 * std::max(window.width, window.height);
    if (radius_px <= 0 || half_px <= kWideSearchRadii * radius_px) return base;
    const int kind = base == &detector ? 0 : base == &blur_detector ? 1 : 2;
    if (kind == 2 && base != &full_frame_detector) return base;
    const double min_r = std::max(options.detection.hough.min_radius_px, 1.0);
    const int band = std::clamp(
        static_cast<int>(std::lround(std::log(radius_px / min_r) / std::log(kRadiusBandRatio))), 0,
        radius_bands - 1);
    return band_detectors[static_cast<std::size_t>(3 * band + kind)].get();
  }

  // Scores by shape alone (edge support and fit), for tiles where colour cannot tell.
  static MarkerDetector::Options ShapeOnly(MarkerDetector::Options d) {
    d.colour_weight = 0.0;
    return d;
  }

  // Acquisition tiles hold clutter: a wheel's spokes and rim give Hough dozens of circles
  // with more votes than a small ball beside them (on the athlete sample the sixth marker,
  // next to the wheel, ranked ~45th of 60 in its tile and the ROI detector's 32 never
  // proposed it). Every circle of a tile is refined; ranking is left to RankForAcquisition.
  //
  // Not cheaper at equal recall (measured, BM_FullFrameAcquisition CPU 150 ms here): Hough at
  // half resolution for r >= 10 px (4..11.5 px at full resolution) costs 74 ms but loses
  // a sample marker (P@1 0.918 -> 0.756; also with 4..16 px), because restricted to small radii a
  // ball's own highlight (r ~6 px, 5 px from its centre) outvotes its centre and min_dist
  // suppresses it, and at half resolution its rim no longer reaches 16 votes. Halving the threshold
  // there (votes scale with rim pixels) recovers it (0.916) but proposes so many more
  // circles to refine that the pass costs 152 ms. An accumulator at dp = 2 costs more (157..
  // 188 ms) and loses markers (sample 0.78, lowlight 0.50 -> 0.37..0.47).
  static MarkerDetector::Options AcquisitionOptions(const Options& o) {
    MarkerDetector::Options d = o.detection;
    d.hough.max_candidates = std::max(d.hough.max_candidates, 128);
    d.max_refined = std::max(d.max_refined, 128);
    d.max_candidates = std::max(d.max_candidates, 16);
    return d;
  }

  // Fast markers: rims smeared into ramps are edges too, and their profiles must hold them.
  static MarkerDetector::Options BlurOptions(const Options& o) {
    MarkerDetector::Options d = o.detection;
    d.refinement.max_edge_sigma_px =
        std::max(d.refinement.max_edge_sigma_px, o.blur_max_edge_sigma_px);
    d.refinement.profile_half_width_px = std::clamp(
        std::max(d.refinement.profile_half_width_px, 1.6 * o.blur_max_edge_sigma_px), 2.0, 20.0);
    return d;
  }

  // A marker travelling so far per frame that its rims are smeared into ramps.
  // With hysteresis: a marker whose speed hovers about the threshold is smeared alike on every
  // frame, and its filtered speed's noise must not switch it between the sharp and the smeared
  // model from frame to frame (on exits, seed 11, a marker at 5.0..5.1 px a frame alternated:
  // every other frame its smeared rim was fitted as a sharp one, 1..1.5 px behind, and trusted
  // at 0.2..0.4 px).
  bool IsFast(const Track& t, double dt_s) const {
    return t.filter.velocity_px_s().norm() * dt_s >
           options.blur_speed_px_per_frame * (t.was_fast ? kLeaveFastSpeedShare : 1.0);
  }
  // The detector for a marker moving at its filtered velocity over dt_s.
  MarkerDetector* DetectorFor(const Track& t, double dt_s) {
    return IsFast(t, dt_s) ? &blur_detector : &detector;
  }

  // Full-frame searches want many candidates (every marker and what looks like one).
  static MarkerDetector::Options FullFrameOptions(const Options& o) {
    MarkerDetector::Options d = o.detection;
    d.max_candidates = std::max(d.max_candidates, 4 * o.max_markers + 8);
    d.max_refined = std::max(d.max_refined, d.max_candidates);
    return d;
  }

  Options options;
  MarkerDetector detector;             // search windows
  MarkerDetector blur_detector;        // search windows of fast (motion-blurred) markers
  MarkerDetector full_frame_detector;  // acquisition and re-acquisition over the whole frame

  MarkerDetector acquisition_detector;        // Acquire's tiles
  MarkerDetector acquisition_shape_detector;  // Acquire's tiles without signature pixels
  HsvDetector signature_mask;                 // which tiles hold signature pixels
  // SearchDetector's twins of detector, blur_detector and full_frame_detector, three per
  // radius band, whose Hough looks only for the radii of a marker in that band.
  std::vector<std::unique_ptr<MarkerDetector>> band_detectors;
  int radius_bands = 0;
  std::vector<Track> tracks;
  cv::Size frame_size;
  int frame_type = -1;
  std::int64_t frame_index = -1;
  double last_time_s = 0.0;
  std::int64_t frames_since_full_search = 0;
  int acquisition_target = 0;       // markers asked for; more are acquired while fewer are known
  double last_acquisition_s = 0.0;  // time of the last search for new markers
  FrameResult result;
  FrameResult initial_result;

  // Per-frame scratch, kept so steady state does not allocate.
  // This frame's and the previous frame's gray image, converted where they are read (see
  // internal::LazyGray): every reader of `gray` first Ensure()s its region of gray_lazy
  // (EnsureGrayAround); of `prev_gray` only the tracker's seeds are read, and those regions
  // are converted before the frame goes (EnsureTrackerSeeds).
  mutable internal::LazyGray gray_lazy, prev_gray_lazy;
  cv::Mat gray, prev_gray;        // their images
  cv::Mat level_bgr, level_gray;  // FrameLevelOfFrame's samples
  // RimContrastOf's circles of this frame and their rim step.
  mutable std::vector<std::pair<Circle, RimStep>> rim_contrast_cache;
  double frame_level = 1.0;  // gray levels, FrameLevel(gray) of this frame
  std::vector<CircleCandidate> roi_candidates;
  std::vector<Candidate> candidates;
  std::vector<double> cost;
  std::vector<int> assignment;
  std::vector<int> lost_tracks;
  std::vector<char> taken;  // candidates assigned to a followed marker this frame
  cv::Mat match_scores;     // MatchLastLook's correlation map (a view into look_matcher)
  internal::NccMatcher look_matcher;
  AssignmentSolver solver;

  std::vector<double> set_radii;    // RankForAcquisition's marker radii
  std::vector<Circle> set_circles;  // RankForAcquisition's best separate candidates

  // `expected_r` is the marker's filtered radius. A detection much smaller or larger is most
  // likely a partly hidden or merged disc whose centre is biased, so it is trusted less
  // rather than allowed to bend the velocity.
  CircleMeasurement MeasurementOf(const CircleCandidate& c, double expected_r) const {
    CircleMeasurement m;
    m.circle = c.circle;
    // A refined fit's residual says how well the edge agrees with a circle; unrefined
    // candidates are trusted less.
    double sigma = c.refined ? c.fit_residual_px : 0.1 * c.circle.r + 1.0;
    const double relative_radius_change =
        std::abs(c.circle.r - expected_r) / std::max(expected_r, 1.0);
    sigma *= 1.0 + 10.0 * std::max(0.0, relative_radius_change - 0.08);
    // A dim marker's short arc (see kWellSupportedEdgeShare): the centre's sigma grows with
    // the square of the missing share of the rim, the radius's with its sixth power.
    double short_arc = 1.0;
    if (c.refined && c.edge_support > 0 && c.edge_support < kWellSupportedEdgeShare &&
        RimContrastOf(c.circle) < kDimRimContrastGray) {
      const double missing = kWellSupportedEdgeShare / c.edge_support;
      short_arc = missing * missing;
    }
    m.position_sigma_px = std::max(options.min_position_sigma_px, sigma * short_arc);
    m.radius_sigma_px =
        std::max(options.min_position_sigma_px, sigma * short_arc * short_arc * short_arc);
    return m;
  }

  // Makes this frame's gray pixels within half_px of (cx, cy) valid (bilinear neighbours
  // included).
  void EnsureGrayAround(double cx, double cy, double half_px) const {
    if (!(std::isfinite(cx) && std::isfinite(cy) && std::isfinite(half_px))) {
      gray_lazy.EnsureAll();
      return;
    }
    const double w = frame_size.width, h = frame_size.height;
    const int x0 = static_cast<int>(std::floor(std::clamp(cx - half_px, -2.0, w))) - 1;
    const int y0 = static_cast<int>(std::floor(std::clamp(cy - half_px, -2.0, h))) - 1;
    const int x1 = static_cast<int>(std::ceil(std::clamp(cx + half_px, -2.0, w))) + 2;
    const int y1 = static_cast<int>(std::ceil(std::clamp(cy + half_px, -2.0, h))) + 2;
    gray_lazy.Ensure(cv::Rect(x0, y0, x1 - x0, y1 - y0));
  }

  // RimStepOf(gray, c, 0).contrast_gray, computed once per circle and frame. Why: the
  // assignment's cost matrix asks for it for every marker a candidate might be, and the
  // update again (athlete sample: 33 calls for ~6 circles a frame, 7 % of the tracking
  // thread's instructions).
  double RimContrastOf(const Circle& c) const { return CachedRimStepOf(c).contrast_gray; }
  RimStep CachedRimStepOf(const Circle& c) const {
    for (const auto& [circle, step] : rim_contrast_cache) {
      if (circle.cx == c.cx && circle.cy == c.cy && circle.r == c.r) return step;
    }
    // RimStepOf samples out to 1.5 r.
    EnsureGrayAround(c.cx, c.cy, 1.5 * std::abs(c.r) + 1.0);
    const RimStep step = RimStepOf(gray, c, 0.0);
    if (rim_contrast_cache.size() < rim_contrast_cache.capacity())
      rim_contrast_cache.emplace_back(c, step);
    return step;
  }

  // Marker `t`'s fit `c` rests on a rim too dim to hold its shaded limb: a weak rim step
  // (kDimRimContrastGray), or a ball brighter than its surround but underexposed
  // (kDimDiscGray). Its disc level is the marker's running look (Track::appearance) at this
  // frame's exposure (frame_level), not this fit's disc mean: that one moves with the fit
  // itself (a fit shrunk onto the lit cap samples a brighter disc, one grown onto the
  // shadow a darker one) and with a partial disc just out of an occlusion.
  bool IsDim(const Track& t, const Circle& c) const {
    const RimStep step = CachedRimStepOf(c);
    if (step.contrast_gray < kDimRimContrastGray) return true;
    return step.mean_step_gray > 0 && t.appearance >= 0 &&
           t.appearance * frame_level < kDimDiscGray;
  }

  // Mean gray level over the inner disc (the marker's look, robust to its edge and shadow).
  static double DiscMean(const cv::Mat& image, const Circle& c) {
    constexpr int kGrid = 5;
    double sum = 0.0;
    int n = 0;
    for (int i = 0; i < kGrid; ++i) {
      for (int j = 0; j < kGrid; ++j) {
        const double u = (i / (kGrid - 1.0)) * 2.0 - 1.0, v = (j / (kGrid - 1.0)) * 2.0 - 1.0;
        if (u * u + v * v > 1.0) continue;
        const int x = static_cast<int>(std::lround(c.cx + 0.6 * c.r * u));
        const int y = static_cast<int>(std::lround(c.cy + 0.6 * c.r * v));
        if (x < 0 || y < 0 || x >= image.cols || y >= image.rows) continue;
        sum += image.at<unsigned char>(y, x);
        ++n;
      }
    }
    return n > 0 ? sum / n : -1.0;
  }

  // Mean gray level of the frame, on a sparse grid (a few thousand pixels). Why: a change of
  // exposure, gain or scene light multiplies every pixel's value by the same factor (also
  // after a power-law gamma), so a marker's gray level over the frame's level stays put while
  // the gray level itself changes several-fold (the brightness preset sweeps gain 0.15..2.3;
  // the marker's disc mean over this level stays within 2.6..2.0, clipping included). The
  // surround of the marker is no reference: it changes as the marker moves over the body and
  // the background.
  static double FrameLevel(const cv::Mat& image) {
    constexpr int kStride = 6;
    double sum = 0.0;
    long n = 0;
    for (int y = kStride / 2; y < image.rows; y += kStride) {
      const unsigned char* row = image.ptr<unsigned char>(y);
      for (int x = kStride / 2; x < image.cols; x += kStride, ++n) sum += row[x];
    }
    // A black frame has no level to compare with: 1 gray level keeps the ratios finite.
    return std::max(1.0, n > 0 ? sum / static_cast<double>(n) : 0.0);
  }

  // FrameLevel(gray) of this frame without converting the whole frame: FrameLevel's samples
  // alone, gathered from the BGR frame and converted by the same per-pixel conversion, summed
  // in the same order (so the same value to the last bit).
  double FrameLevelOfFrame(const cv::Mat& frame) {
    if (frame.type() != CV_8UC3) return FrameLevel(gray);  // converted whole (LazyGray)
    constexpr int kStride = 6;                             // FrameLevel's grid
    const int rows = frame.rows > kStride / 2 ? (frame.rows - kStride / 2 - 1) / kStride + 1 : 0;
    const int cols = frame.cols > kStride / 2 ? (frame.cols - kStride / 2 - 1) / kStride + 1 : 0;
    if (rows == 0 || cols == 0) return FrameLevel(cv::Mat());
    // One pixel more per row than converted: each sample but a row's last is copied as a
    // 4-byte word (its 3 bytes and one the next sample overwrites), one move instead of three
    // byte moves; the last pixel's word could read past the frame's end, so it goes by bytes.
    level_bgr.create(rows, cols + 1, CV_8UC3);
    level_gray.create(rows, cols, CV_8UC1);
    constexpr std::size_t kPixel = 3, kSampleStride = kStride * kPixel;
    for (int i = 0; i < rows; ++i) {
      const std::uint8_t* in =
          frame.ptr<std::uint8_t>(kStride / 2 + i * kStride) + kStride / 2 * kPixel;
      std::uint8_t* out = level_bgr.ptr<std::uint8_t>(i);
      const auto last = static_cast<std::size_t>(cols - 1);
      for (std::size_t j = 0; j < last; ++j) {
        std::uint32_t word;
        std::memcpy(&word, in + j * kSampleStride, sizeof(word));
        std::memcpy(out + j * kPixel, &word, sizeof(word));
      }
      std::memcpy(out + last * kPixel, in + last * kSampleStride, kPixel);
    }
    cv::hal::cvtBGRtoGray(level_bgr.data, level_bgr.step[0], level_gray.data, level_gray.step[0],
                          cols, rows, CV_8U, 3, false);
    // Summed as integers: every partial sum of 8-bit levels is an integer far below 2^53, so
    // the double sum of the same terms in any order is exact and equal to it; the integer loop
    // vectorises where the double one could not (~2 % of the tracking thread's instructions).
    std::int64_t sum = 0;
    long n = 0;
    for (int i = 0; i < rows; ++i) {
      const unsigned char* row = level_gray.ptr<unsigned char>(i);
      std::uint32_t row_sum = 0;  // at most 255 * cols
      for (int j = 0; j < cols; ++j) row_sum += row[j];
      sum += row_sum;
      n += cols;
    }
    return std::max(1.0, n > 0 ? static_cast<double>(sum) / static_cast<double>(n) : 0.0);
  }

  // LooksLike of a position-only measurement centred at `at` (a look or anchor match, which
  // measures no radius), judged at the marker's whole-disc size.
  bool LooksLikeAtItsSize(const Track& t, const Circle& at) const {
    CircleCandidate disc;
    disc.circle = at;
    disc.circle.r = t.marker_r;
    return LooksLike(t, disc);
  }

  // After a gap, a candidate must also look like the marker did: other balls and bolts of
  // the same size differ in brightness. The marker's look is kept relative to the frame's
  // level, so a change of light during the gap does not make the marker a stranger.
  bool LooksLike(const Track& t, const CircleCandidate& c) const {
    if (t.appearance < 0) return true;
    EnsureGrayAround(c.circle.cx, c.circle.cy, 0.6 * std::abs(c.circle.r) + 1.0);
    const double mean = DiscMean(gray, c.circle);
    const double expected = t.appearance * frame_level;
    return std::abs(mean - expected) <=
           std::max(options.min_appearance_tolerance, options.appearance_tolerance * expected);
  }

  // Whether the disc at `c`'s centre, at the marker's whole-disc size, correlates with marker
  // `t`'s first look at least at kMinCoastFirstLookCorrelation. True when that cannot be told:
  // the marker has no first look, or the disc leaves the frame or holds saturated pixels.
  bool LooksLikeFirstLook(const Track& t, const Circle& c) const {
    if (t.first_look_values.empty() || !(t.first_look_r > 0) || t.first_look_dim) return true;
    EnsureGrayAround(c.cx, c.cy, 1.5 * t.marker_r + 2.0);
    const double correlation = FirstLookCorrelation(t, c.cx, c.cy, t.marker_r / t.first_look_r);
    return correlation == kNoFirstLookCorrelation || correlation >= kMinCoastFirstLookCorrelation;
  }

  // Disc mean of `c` relative to the frame's level, or -1 when it cannot be sampled.
  double RelativeDiscMean(const Circle& c) const {
    EnsureGrayAround(c.cx, c.cy, 0.6 * std::abs(c.r) + 1.0);
    const double mean = DiscMean(gray, c);
    return mean >= 0 ? mean / frame_level : -1.0;
  }

  void StartTrack(Track* track, const Circle& circle, double time_s, double quality,
                  double position_sigma_px = 0.5) {
    // Rare (a new or re-acquired marker), and the tracker's reads have no simple bound.
    gray_lazy.EnsureAll();
    CircleMeasurement first;
    first.circle = circle;
    first.position_sigma_px = std::max(options.min_position_sigma_px, position_sigma_px);
    first.radius_sigma_px = first.position_sigma_px;
    if (options.record_for_smoothing) track->filter.set_recorder(&track->smoother);
    track->filter.Init(first, time_s);
    track->status = MarkerStatus::kMeasured;
    track->quality = quality;
    track->last_measured = circle;
    track->last_measured_time_s = time_s;
    track->marker_r = circle.r;
    track->turn_rate_rad_s = 0.0;
    track->has_turn_velocity = false;
    track->left_frame = false;
    track->appearance = RelativeDiscMean(circle);
    // The first look is taken on the first start, dim or not, and not later, where the
    // filter's circle it would be centred on carries the error of the dim frames (brightness
    // preset, seeds 7 and 11: taken at the first bright, whole fit after them, 0.3..0.8 px off,
    // and every match carried that offset: seed 11 P@1 0.992 -> 0.987). Centred on the fit
    // instead, it is no better: on brightness seed 3 marker 4's first bright, whole,
    // well-supported fit comes at frame 117, inside the 80 frames (72..150) where its fits grow
    // 1.2 px onto the sleeve's outline and shift 1.6 px; seed 23's marker 0 never has one.
    // A dim start's look is the start's circle (Init's: the marker) in a dim frame, where the
    // shaded limb has sunk into the noise; matched where the marker is bright, its centre was
    // 0.2..0.6 px from the truth on seed 3's marker 4 at frames 72..117, where the fits were
    // 0.3..0.8 px off and growing. But judging candidates by it (LooksLikeFirstLook, the coasting
    // look's worst quarter), mostly in dim frames, refused the right ones: lowlight seed 3, markers
    // 2 and 5 on the sleeve, 15 -> 23 and 15 -> 22 frames > 1 px (P@1 0.947 -> 0.933). So it is
    // used only as the bright frames' measurement (first_look_dim). Brightness P@1 seeds 3 / 7 / 11
    // / 23 / 77 / 2019 / 42: 0.915 / 0.985 / 0.994 / 0.906 / 0.990 / 0.997 / 1.000 without it,
    // 0.942 / 0.995 / 0.995 / 0.912 / 0.995 / 0.995 / 1.000 with it; lowlight byte-identical.
    if (!track->started) {
      StoreFirstLook(track, circle);
      track->first_look_dim = IsDim(*track, circle);
      track->first_look_sample_count = 0;
      track->first_look_calibrated = false;
      track->first_look_agreement.Reset();
    }
    track->started = true;
    StoreLook(track);
    // A marker taken back after a loss keeps the look it had where it was known well: the
    // re-acquiring fit may be a dim, biased one.
    if (track->anchor_look.empty() ||
        std::abs(std::log(circle.r / std::max(track->anchor_centre.r, 0.5))) >
            kMaxAnchorScaleLogRatio)
      StoreAnchor(track, circle);
    // The tracker is seeded afresh on each use (TrackFromLastFrame); running it once here
    // sizes its scratch for this marker, so that its first use does not allocate.
    if (options.use_tracker) {
      track->tracker.Init(gray, circle);
      track->tracker.Update(gray, cv::Point2d(circle.cx, circle.cy));
    }
  }

  void FillResult(FrameResult* out, double time_s) const {
    out->frame_index = frame_index;
    out->time_s = time_s;
    out->markers.resize(tracks.size());
    out->markers_found = 0;
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      const Track& t = tracks[i];
      MarkerState& s = out->markers[i];
      s.id = t.id;
      s.status = t.status;
      s.quality = t.status == MarkerStatus::kMeasured ? t.quality : 0.0;
      if (t.status != MarkerStatus::kLost) ++out->markers_found;
      if (t.status == MarkerStatus::kLost) {
        s.circle = Circle{};
        s.vx_px_s = s.vy_px_s = 0.0;
      } else {
        s.circle = t.filter.circle();
        // The radius velocity is not extrapolated through a gap: a marker keeps its size.
        if (t.status == MarkerStatus::kPredicted) s.circle.r = t.marker_r;
        s.circle.r = std::max(s.circle.r, kMinOutputRadiusPx);
        const Eigen::Vector2d v = t.filter.velocity_px_s();
        s.vx_px_s = v.x();
        s.vy_px_s = v.y();
      }
    }
  }

  void Record(Track* t) {
    if (!options.record_for_smoothing) return;
    t->recorded_frames.push_back(frame_index);
    t->recorded_status.push_back(t->status);
    t->recorded_quality.push_back(t->status == MarkerStatus::kMeasured ? t->quality : 0.0);
    // A frame may hold two steps (predict, then a re-acquisition's Init); the last one is
    // the frame's state.
    t->recorded_step.push_back(t->smoother.size() - 1);
  }

  void CheckUsable(const cv::Mat& frame) const {
    const std::string problem = DescribeFrameProblem(frame);
    if (!problem.empty()) throw std::invalid_argument("Engine: " + problem);
  }

  void BeginSequence(const cv::Mat& frame, double time_s, std::int64_t first_frame_index) {
    CheckUsable(frame);
    if (!std::isfinite(time_s))
      throw std::invalid_argument("Engine: the first timestamp is not finite");
    frame_size = frame.size();
    frame_type = frame.type();
    frame_index = first_frame_index;
    gray_lazy.Begin(frame);
    gray_lazy.EnsureAll();
    gray = gray_lazy.image();
    frame_level = FrameLevel(gray);
    prev_gray_lazy.Release();
    prev_gray.release();
    last_time_s = time_s;
    rim_contrast_cache.clear();
    rim_contrast_cache.reserve(static_cast<std::size_t>(options.max_markers) * 8 + 64);
    tracks.clear();
    tracks.reserve(static_cast<std::size_t>(options.max_markers));
    candidates.reserve(static_cast<std::size_t>(options.max_markers) * 8 + 64);
    // The assignment's problem is at most every marker against every candidate.
    const auto max_rows = static_cast<std::size_t>(options.max_markers);
    internal::ReserveScratch(&cost, max_rows * candidates.capacity());
    internal::ReserveScratch(&taken, candidates.capacity());
    internal::ReserveScratch(&assignment, max_rows);
    internal::ReserveScratch(&lost_tracks, max_rows);
    solver.Reserve(options.max_markers, static_cast<int>(candidates.capacity()));
    // A detector writes at most its max_candidates (the whole-frame one the most).
    roi_candidates.reserve(static_cast<std::size_t>(full_frame_detector.options().max_candidates));
    ReserveWindowScratch();
  }

  // Issue 7: steady state allocates nothing. Every per-marker step runs on scratch that grows
  // only when a window is larger than any before, and a marker's window grows while it coasts
  // (its uncertainty widens the search up to max_search_half_px): without this, the first
  // occlusion of a run would allocate, on the tracking thread of a live 240 fps capture.
  // So the window detectors and the look matcher are sized here for the largest window and
  // the largest marker the detectors look for.
  void ReserveWindowScratch() {
    const double max_r =
        std::max(options.detection.hough.max_radius_px, options.detection.hsv.max_radius_px);
    // SearchWindow spans up to 2 half + 2 px.
    const int side = 2 * static_cast<int>(std::ceil(options.max_search_half_px)) + 2;
    const cv::Rect largest = cv::Rect(0, 0, side, side) & cv::Rect(cv::Point(0, 0), frame_size);
    if (largest.area() == 0) return;
    detector.Reserve(largest.size(), max_r);
    blur_detector.Reserve(largest.size(), max_r);
    // A coasting marker's wide search runs its radius band's twin (SearchDetector).
    for (auto& band_detector : band_detectors) band_detector->Reserve(largest.size(), max_r);
    const int look_side = 2 * static_cast<int>(std::lround(max_r)) + 1;
    look_matcher.Reserve(cv::Size(std::min(frame_size.width, largest.width + look_side),
                                  std::min(frame_size.height, largest.height + look_side)),
                         cv::Size(look_side, look_side));
  }

  // Share of the disc inside the image, 0..1 (sampled on a grid near the border). A circle
  // mostly outside the frame is not measured: its fit rests on a short arc and would be a
  // ghost as the marker leaves.
  // Share of the circle's rim inside the image, 0..1 (kRimRays points on it).
  double RimInsideShare(const Circle& c) const {
    if (c.cx - c.r >= 0 && c.cy - c.r >= 0 && c.cx + c.r <= frame_size.width - 1 &&
        c.cy + c.r <= frame_size.height - 1)
      return 1.0;
    int inside = 0;
    for (int k = 0; k < kRimRays; ++k) {
      const double a = 2.0 * CV_PI * k / kRimRays;
      const double x = c.cx + c.r * std::cos(a), y = c.cy + c.r * std::sin(a);
      if (x >= 0 && y >= 0 && x <= frame_size.width - 1 && y <= frame_size.height - 1) ++inside;
    }
    return static_cast<double>(inside) / kRimRays;
  }

  double InsideFraction(const Circle& c) const {
    if (c.cx - c.r >= -0.5 && c.cy - c.r >= -0.5 && c.cx + c.r <= frame_size.width - 0.5 &&
        c.cy + c.r <= frame_size.height - 0.5) {
      return 1.0;
    }
    constexpr int kGrid = 16;
    int inside = 0, total = 0;
    for (int i = 0; i < kGrid; ++i) {
      for (int j = 0; j < kGrid; ++j) {
        const double u = (i + 0.5) / kGrid * 2.0 - 1.0, v = (j + 0.5) / kGrid * 2.0 - 1.0;
        if (u * u + v * v > 1.0) continue;
        ++total;
        const double x = c.cx + c.r * u, y = c.cy + c.r * v;
        if (x >= -0.5 && y >= -0.5 && x < frame_size.width - 0.5 && y < frame_size.height - 0.5)
          ++inside;
      }
    }
    return total > 0 ? static_cast<double>(inside) / total : 0.0;
  }

  bool NearActiveTrack(const Circle& c) const {
    for (const Track& t : tracks) {
      if (t.status == MarkerStatus::kLost) continue;
      const Circle tc = t.filter.circle();
      if (Distance(tc, c) < options.min_separation_radii * std::max(tc.r, c.r)) return true;
    }
    return false;
  }

  // Adds a candidate unless the same circle is already listed (seen from another window).
  void AddCandidate(const CircleCandidate& c, int found_by) {
    if (InsideFraction(c.circle) < options.min_inside_fraction) return;
    for (Candidate& other : candidates) {
      if (Distance(other.detection.circle, c.circle) < 0.5 * std::max(c.circle.r, 1.0)) {
        if (c.score > other.detection.score) other = {c, found_by};
        return;
      }
    }
    candidates.push_back({c, found_by});
  }

  void DetectIn(MarkerDetector* d, const cv::Mat& frame, const cv::Rect& window,
                const std::optional<Circle>& prior, double prior_sigma_px, int found_by) {
    if (window.area() == 0) return;
    roi_candidates.clear();
    d->Detect(frame, gray, window, prior, prior_sigma_px, &roi_candidates, &gray_lazy);
    for (const CircleCandidate& c : roi_candidates) AddCandidate(c, found_by);
  }

  // Full-frame candidates far enough from every active marker (acquisition, re-acquisition).
  void FullFrameCandidates(const cv::Mat& frame) {
    DetectIn(&full_frame_detector, frame, cv::Rect(0, 0, frame_size.width, frame_size.height),
             std::nullopt, 0.0, -1);
  }

  // Acquisition: the window detector over overlapping tiles of the whole frame. Measured on the
  // athlete sample, the full-frame (HSV) path finds none of six gray markers on a dark
  // background while the tiles find all six among the top candidates; it costs tens of
  // milliseconds, once.
  //
  // A tile where fewer pixels match the signature than a fifth of the smallest marker's disc
  // (the ROI detector's rule for a window, kMinColourEvidence) holds no marker that shows
  // the signature: the light has changed (a dark frame pushes gray markers below the
  // signature's V range, glare above it), so the candidates there are scored by shape alone
  // instead of being voted down by colour. Measured on the lowlight preset: with colour,
  // no marker of frame 0 scored the 0.5 that acquisition asks for; by shape, four did.
  // `by_shape_alone` scores every tile by shape (AcquireByShapeToo). Returns whether colour
  // scored any tile.
  bool TiledCandidates(const cv::Mat& frame, bool by_shape_alone) {
    constexpr double kMinColourEvidence = 0.2;
    const int tile = std::max(32, options.acquisition_tile_px);
    const int step = std::max(16, tile * 3 / 4);
    const cv::Rect whole(0, 0, frame_size.width, frame_size.height);
    const double min_r = options.detection.hough.min_radius_px;
    const double min_matched_px = kMinColourEvidence * CV_PI * min_r * min_r;
    const bool use_colour = options.detection.source != DetectorSource::kHough && !by_shape_alone;
    if (use_colour) signature_mask.ComputeMask(frame, whole);
    bool colour_scored = false;
    for (int y = 0; y < frame_size.height; y += step) {
      for (int x = 0; x < frame_size.width; x += step) {
        const cv::Rect window = cv::Rect(x, y, tile, tile) & whole;
        MarkerDetector* d = &acquisition_detector;
        if (use_colour) {
          // A disc covering the whole tile: its matched share is the tile's.
          const Circle cover{window.x + 0.5 * (window.width - 1),
                             window.y + 0.5 * (window.height - 1),
                             0.5 * std::hypot(window.width, window.height) + 1.0};
          if (signature_mask.ColourScore(cover) * window.area() < min_matched_px)
            d = &acquisition_shape_detector;
        } else if (by_shape_alone) {
          d = &acquisition_shape_detector;
        }
        colour_scored = colour_scored || (use_colour && d == &acquisition_detector);
        DetectIn(d, frame, window, std::nullopt, 0.0, -1);
      }
    }
    return colour_scored;
  }

  // Whether a candidate steps one way across its whole rim, as a ball does (kMinBallPolarity).
  // The first frame's colour pass fills the slots asked for without it: the markers are expected
  // in view, and the best of its ranked candidates are the markers. A slot still empty after
  // that (a marker not in view yet, or not of the signature's colour) is filled only by a
  // ball's whole rim, as such a marker may never come and the best of what remains is then
  // clutter. Measured on av1 (20 fps): without it, the edges of a door and of a cabinet
  // (polarity 0.53-0.56) took two of the ten slots for the whole clip.
  static bool ShowsWholeBallRim(const Candidate& c) { return c.rim_polarity >= kMinBallPolarity; }

  // Whether acquisition searches the tiles again by shape alone while markers are missing.
  // Why: the signature is a guess about the markers' colour until it is calibrated (the
  // default is a gray ball), and a tile holding pixels of that colour (a white table under
  // coloured balls, on av1) scores every ball of another colour down to its rim alone,
  // below what acquisition asks for: on av1 no ball of ten was acquired. Scoring every tile
  // by shape alone instead takes clutter for markers where the signature is right (the
  // athlete sample: P@1 0.934 -> 0.609, two non-markers), so shape only fills the slots that
  // colour left empty, and RankForAcquisition's rim and size tests judge what it proposes.
  bool AcquireByShapeToo(bool colour_scored) const {
    return colour_scored && static_cast<int>(tracks.size()) < acquisition_target;
  }

  // Ranks `candidates` for automatic acquisition, best first, and drops those that cannot be
  // a marker. One frame's detection score says how well a circle fits edges; a wheel's
  // spokes, a hub or a limb's outline fit circles too. What a lab's markers share, and those
  // do not: a ball's whole rim steps one way (RimStepOf), markers are made to stand out (a
  // candidate much fainter than the clearest ball is more likely background), and one kind
  // of marker on one body shows a consistent size. `wanted` is how many markers are sought.
  void RankForAcquisition(int wanted) {
    const double min_step = options.detection.refinement.min_edge_contrast;
    for (Candidate& c : candidates) {
      c.acquisition_score = 0.0;
      // A ball has a rim: a colour blob without one is no start for a track.
      if (!c.detection.refined) continue;
      const RimStep step = RimStepOf(gray, c.detection.circle, min_step);
      c.acquisition_score = c.detection.score * step.polarity;
      c.rim_contrast_gray = step.contrast_gray;
      c.rim_polarity = step.polarity;
      if (step.polarity < kMinBallPolarity) c.acquisition_score = -c.acquisition_score;
    }
    // Parts of a ball (its highlight, its terminator) are not markers.
    for (Candidate& part : candidates) {
      if (part.acquisition_score == 0.0) continue;
      for (const Candidate& ball : candidates) {
        if (&ball == &part || ball.acquisition_score <= 0.0) continue;
        const Circle& b = ball.detection.circle;
        const Circle& p = part.detection.circle;
        if (b.r <= p.r || b.r > kMaxPartRadiusRatio * p.r) continue;
        if (Distance(b, p) + p.r <= 1.15 * b.r) {
          part.acquisition_score = 0.0;
          break;
        }
      }
    }
    double clearest_gray = 0.0;
    for (const Candidate& c : candidates) {
      if (c.acquisition_score > 0.0 && c.detection.score >= options.min_reacquire_score)
        clearest_gray = std::max(clearest_gray, c.rim_contrast_gray);
    }
    const double contrast_floor = options.acquisition_contrast_ratio * clearest_gray;
    for (Candidate& c : candidates) {
      c.acquisition_score = std::abs(c.acquisition_score);
      if (contrast_floor > 0.0 && c.rim_contrast_gray < contrast_floor)
        c.acquisition_score *= c.rim_contrast_gray / contrast_floor;
    }
    // The set's radius: the markers already followed, or else the median of the best
    // candidates (each counted once).
    set_radii.clear();
    for (const Track& t : tracks) set_radii.push_back(t.marker_r);
    if (set_radii.empty()) {
      std::stable_sort(candidates.begin(), candidates.end(),
                       [](const Candidate& a, const Candidate& b) {
                         return a.acquisition_score > b.acquisition_score;
                       });
      set_circles.clear();
      for (const Candidate& c : candidates) {
        if (static_cast<int>(set_circles.size()) >= wanted || c.acquisition_score <= 0.0) break;
        bool separate = true;
        for (const Circle& o : set_circles) {
          if (Distance(o, c.detection.circle) <
              options.min_separation_radii * std::max(o.r, c.detection.circle.r))
            separate = false;
        }
        if (!separate) continue;
        set_circles.push_back(c.detection.circle);
        set_radii.push_back(c.detection.circle.r);
      }
    }
    if (!set_radii.empty()) {
      const auto middle = set_radii.begin() + static_cast<std::ptrdiff_t>(set_radii.size() / 2);
      std::nth_element(set_radii.begin(), middle, set_radii.end());
      const double set_r = std::max(*middle, 0.5);
      for (Candidate& c : candidates) {
        const double z = std::log(std::max(c.detection.circle.r, 0.5) / set_r) /
                         options.acquisition_radius_log_sigma;
        c.acquisition_score *= std::exp(-0.5 * z * z);
      }
    }
    std::stable_sort(candidates.begin(), candidates.end(),
                     [](const Candidate& a, const Candidate& b) {
                       return a.acquisition_score > b.acquisition_score;
                     });
    while (!candidates.empty() && !(candidates.back().acquisition_score > 0.0))
      candidates.pop_back();
  }

  // Markers asked for but not found yet (not in view on the first frame, say) are searched
  // for now and then; new ones get the next ids.
  void AcquireNewMarkers(const cv::Mat& frame, double time_s) {
    if (static_cast<int>(tracks.size()) >= acquisition_target) return;
    if (time_s - last_acquisition_s < options.acquisition_interval_s) return;
    last_acquisition_s = time_s;
    gray_lazy.EnsureAll();  // every tile is searched, every candidate's rim sampled
    candidates.clear();
    const bool colour_scored = TiledCandidates(frame, false);
    RankForAcquisition(acquisition_target - static_cast<int>(tracks.size()));
    TakeNewMarkers(time_s);
    if (AcquireByShapeToo(colour_scored)) {
      candidates.clear();
      TiledCandidates(frame, true);
      RankForAcquisition(acquisition_target - static_cast<int>(tracks.size()));
      TakeNewMarkers(time_s);
    }
  }

  // Starts a marker on each of `candidates` (ranked) while markers are missing; new ones get
  // the next ids.
  void TakeNewMarkers(double time_s) {
    for (const Candidate& c : candidates) {
      if (static_cast<int>(tracks.size()) >= acquisition_target) break;
      if (c.detection.score < options.min_reacquire_score) continue;
      if (!ShowsWholeBallRim(c)) continue;
      if (NearActiveTrack(c.detection.circle) || MayBeLostMarker(c.detection, time_s)) continue;
      int id = 0;
      for (const Track& t : tracks) id = std::max(id, t.id + 1);
      tracks.emplace_back(id, options);
      StartTrack(&tracks.back(), c.detection.circle, time_s, c.detection.score);
      // Earlier frames of a late marker are recorded as lost, so smoothing stays aligned.
      if (options.record_for_smoothing && !tracks.front().recorded_frames.empty()) {
        Track& t = tracks.back();
        const Track& first = tracks.front();
        for (std::size_t f = 0; f < first.recorded_frames.size(); ++f) {
          t.recorded_frames.push_back(first.recorded_frames[f]);
          t.recorded_status.push_back(MarkerStatus::kLost);
          t.recorded_quality.push_back(0.0);
          t.recorded_step.push_back(0);
        }
      }
    }
  }

  // A candidate that a lost marker may take back is left to re-acquisition (same id). Only
  // one it may take: a lost marker's reach grows to max_reacquire_distance_px within a
  // fraction of a second, and the disc of that radius around each marker lost for good
  // (gone out of view, or lost on scenery) kept every other ball there from being acquired
  // for the rest of the clip (av1: three such markers, balls of other colours and sizes in
  // their reach never acquired).
  bool MayBeLostMarker(const CircleCandidate& c, double time_s) const {
    for (const Track& t : tracks) {
      if (t.status == MarkerStatus::kLost && ReacquisitionCost(t, c, time_s) < kForbiddenCost)
        return true;
    }
    return false;
  }

  // Whether a detection of followed marker `t` (before its update) shows the whole disc. A
  // disc cut by the frame edge does not. Nor does one clearly smaller than the marker whose
  // centre moved off the prediction towards one side: what remains of a disc partly hidden by
  // an edge is a smaller circle inside it, near the visible side. A smaller circle where the
  // marker was predicted is the whole marker, whose size the filter had overestimated.
  bool IsWholeDisc(const Track& t, const Circle& detected) const {
    if (InsideFraction(detected) < 1.0) return false;
    const double shortfall_px = t.marker_r - detected.r;
    if (shortfall_px <= (1.0 - options.min_whole_disc_radius_ratio) * t.marker_r) return true;
    return Distance(detected, t.filter.circle()) < 0.5 * shortfall_px;
  }

  // Distance of a circle's centre to the nearest frame edge.
  double BorderDistancePx(const Circle& c) const {
    return std::min(std::min(c.cx, frame_size.width - 1.0 - c.cx),
                    std::min(c.cy, frame_size.height - 1.0 - c.cy));
  }

  // How far inside the frame a marker that left it can be when it is seen again. The border
  // is searched on every frame while it is out (SearchFrameBorders), and a disc half inside
  // the frame is already found, so since it came back it has moved inward for at most two
  // frames (one missed detection), at its speed when it left or the search's speed,
  // whichever is larger. A candidate deeper inside was in view while the marker was out:
  // another ball, a bolt.
  double EntryMarginPx(const Track& t, double time_s) const {
    const double frame_dt_s = std::max(time_s - last_time_s, 0.0);
    const double speed_px_s = std::max(options.reacquire_speed_px_s, t.lost_speed_px_s);
    return t.marker_r + speed_px_s * 2.0 * frame_dt_s;
  }

  // How far a lost marker may be from where it was lost: it grows with the time since.
  double ReachPx(const Track& t, double time_s) const {
    return std::min(options.max_reacquire_distance_px,
                    2.0 * t.marker_r + options.reacquire_speed_px_s * (time_s - t.lost_since_s));
  }

  void MarkLost(Track* t, double time_s) {
    t->status = MarkerStatus::kLost;
    t->lost_since_s = time_s;
    // Where to look for it again: the last prediction, pulled back into the frame (a marker
    // that left comes back near where it went out).
    const Circle p = t->filter.circle();
    // Its size is the whole disc's: the last raw detections of a marker leaving the frame or
    // going behind something are partial discs, too small.
    t->lost_anchor = Circle{std::clamp(p.cx, 0.0, frame_size.width - 1.0),
                            std::clamp(p.cy, 0.0, frame_size.height - 1.0), t->marker_r};
    // A marker that could not be measured because it was leaving the frame can only come back
    // across the frame's border (Reacquire).
    t->left_frame = InsideFraction(Circle{p.cx, p.cy, t->marker_r}) < options.min_inside_fraction;
    t->lost_speed_px_s = t->filter.velocity_px_s().norm();
    // A marker is lost out of the frame once its prediction has left it wholly (or after its
    // coast): this frame shows what the border holds without it.
    if (t->left_frame) {
      gray_lazy.EnsureAll();
      gray.copyTo(t->scene_while_out);
    }
  }

  // The acceleration that turns the marker's velocity by its turn rate over dt_s (a marker on
  // an arc keeps turning, also while it is hidden): a = (R(w dt) v - v) / dt, so that the
  // predicted speed stays the same and the position moves along the chord. Zero for a slow
  // marker, whose heading is mostly noise.
  Eigen::Vector2d TurnAcceleration(const Track& t, double dt_s) const {
    const Eigen::Vector2d v = t.filter.velocity_px_s();
    if (!(dt_s > 0) || t.status == MarkerStatus::kLost ||
        v.norm() * dt_s < options.turn_min_speed_px_per_frame)
      return Eigen::Vector2d::Zero();
    const double angle =
        std::clamp(t.turn_rate_rad_s * dt_s, -kMaxTurnPerStepRad, kMaxTurnPerStepRad);
    // A turn within the heading's own noise (the velocity's sigma over the speed, when the
    // turn rate was last measured: a coasting marker's velocity grows uncertain, its turn does
    // not) is not told from a straight path: a noisy turn rate would bend a straight
    // prediction.
    if (std::abs(angle) < kTurnSignificanceSigmas * t.turn_heading_sigma_rad)
      return Eigen::Vector2d::Zero();
    const double c = std::cos(angle), s = std::sin(angle);
    const Eigen::Vector2d turned(c * v.x() - s * v.y(), s * v.x() + c * v.y());
    return (turned - v) / dt_s;
  }

  // After a measurement: the heading change of the filtered velocity since the last measured
  // frame updates the turn rate (both velocities must be fast enough to have a heading).
  // A measurement biased by a neighbour (`reliable` false, NearOtherMarker) changes neither
  // the turn rate nor the velocity it is measured from: the next clean measurement's heading
  // change, over the whole span since the last clean one, is the turn over that span.
  void UpdateTurnRate(Track* t, double time_s, bool reliable = true) {
    if (!reliable && t->has_turn_velocity) return;
    const Eigen::Vector2d v = t->filter.velocity_px_s();
    const double dt_s = time_s - t->turn_velocity_time_s;
    const double frame_dt_s = std::max(time_s - last_time_s, 1e-6);
    const double min_speed_px_s = options.turn_min_speed_px_per_frame / frame_dt_s;
    if (t->has_turn_velocity && dt_s > 0 && v.norm() >= min_speed_px_s &&
        t->turn_velocity_px_s.norm() >= min_speed_px_s) {
      const Eigen::Vector2d& u = t->turn_velocity_px_s;
      const double turn = std::atan2(u.x() * v.y() - u.y() * v.x(), u.dot(v));
      t->turn_rate_rad_s =
          (1.0 - kTurnRateWeight) * t->turn_rate_rad_s + kTurnRateWeight * turn / dt_s;
    } else {
      t->turn_rate_rad_s = 0.0;
    }
    const KalmanFilter::Covariance& p = t->filter.covariance();
    t->turn_heading_sigma_rad = std::sqrt(0.5 * (p(2, 2) + p(3, 3))) / std::max(v.norm(), 1e-6);
    t->turn_velocity_px_s = v;
    t->turn_velocity_time_s = time_s;
    t->has_turn_velocity = true;
  }

  // Cost of explaining candidate `d` as a measurement of followed marker `t`, or
  // kForbiddenCost when it cannot be one.
  double MeasurementCost(const Track& t, const CircleCandidate& d, double time_s) const {
    // A coasting marker is about to be measured again after a gap: only a candidate of its
    // own size and look, near where it can have drifted to, may take it (distractors wait
    // nearby).
    const bool coasting = t.status == MarkerStatus::kPredicted;
    const Circle predicted = t.filter.circle();
    // The whole disc's size, not the last (possibly partial) detection's: a marker coming out
    // from behind something is taken back only once most of its disc shows.
    const double reference_r = coasting ? t.marker_r : predicted.r;
    // A fast marker's rims along its motion are ramps of motion blur, and its fit scores
    // lower than a sharp disc's (0.35..0.7 on the fast preset's whole, well-fitted streaks):
    // after a coast it is taken back at the score of any measurement; its look and the gate
    // of its prediction guard it.
    const bool fast_coast = coasting && IsFast(t, time_s - last_time_s);
    // The re-acquisition bar guards a window the coast has widened, where a look-alike of the
    // marker's size may wait. While the prediction is still sharp (kTightCoastSigmaRadii) its
    // gate spans about a radius, where no other disc of that size fits without overlapping the
    // marker: a detection there is the marker, and its score says how dark the frame is, not
    // who it is (brightness preset, seed 11, gain ~0.15: the marker's fits scored 0.36..0.63
    // from frame to frame; one frame without a fit and the next ones at 0.36, 0.6 px from the
    // truth, were refused until the coast's still prediction had lost it).
    const bool tight_coast =
        coasting && t.filter.PositionSigmaPx() <= kTightCoastSigmaRadii * reference_r;
    const double min_score = coasting && !fast_coast && !tight_coast ? options.min_reacquire_score
                                                                     : options.min_detection_score;
    if (d.score < min_score || !(d.circle.r > kMinOutputRadiusPx)) return kForbiddenCost;
    if (std::abs(d.circle.r - reference_r) > options.max_radius_change * reference_r + 0.75)
      return kForbiddenCost;
    // A fit on less than half of a rim (the refiner's contract is an arc of 180 degrees or
    // more) may be an occluder's or a shadow's edge near the prediction: it is the marker only
    // if its disc also looks like the marker. Measured: fits seeded from a confident prediction
    // of a marker going behind an occluder (visible share 0.2 .. 0) held on for 3-4 frames at
    // support ~0.3 (occlusion, seeds 7 and 11: ghosts 1.6 % and 1.1 %, 0 with this test).
    if (!coasting && d.refined && d.edge_support < kMinRimShareWithoutLook && !LooksLike(t, d))
      return kForbiddenCost;
    // A followed marker's gate spans more than its radius only where its prediction is
    // unreliable (a new marker's unknown velocity, a manoeuvre, a low frame rate), and there
    // another disc of its size fits the gate too: a candidate whose disc is off the predicted
    // centre is the marker only if it also looks like the marker, as after a gap. Measured:
    // on av1 (20 fps, balls 30-60 px a frame) a track left its ball on its second frame for
    // a door's edge 50-100 px away, measured there for 19 frames (engine precision 0.216 ->
    // 0.242 with this test); on fast, seed 3, P@2 0.949 -> 0.972; exits, seed 42, P@1 0.937 ->
    // 0.951; exits, seed 11, median 0.234 -> 0.233 px; every other guard cell unchanged.
    if (!coasting && Distance(d.circle, predicted) > reference_r && !LooksLike(t, d))
      return kForbiddenCost;
    if (coasting) {
      const double coast_s = time_s - t.last_measured_time_s;
      const double max_drift_px = reference_r + options.coast_drift_px_s * coast_s;
      if (Distance(d.circle, predicted) > max_drift_px || !LooksLike(t, d)) return kForbiddenCost;
      // A hidden marker's prediction may pass over a neighbour: a disc where another marker
      // is expected is that marker, not the hidden one.
      if (ExpectedOtherMarker(t, d.circle)) return kForbiddenCost;
      if (!LooksLikeFirstLook(t, d.circle)) return kForbiddenCost;
    }
    const CircleMeasurement m = MeasurementOf(d, predicted.r);
    if (!t.filter.Gate(m)) return kForbiddenCost;
    return t.filter.MahalanobisSquared(m) - 2.0 * std::log(std::max(d.score, 1e-3));
  }

  // The thesis's tracker gives the estimated ROI when the filter's window held no acceptable
  // candidate: KCF + LK are seeded on last frame's detected circle and follow the marker into
  // this frame, and the detector searches again around their estimate. Returns the index of
  // the accepted candidate, or -1.
  //
  // The tracker runs only then, not on every frame: on the synthetic presets the filter's
  // window already holds the marker on almost every frame, and the tracker costs about as
  // much as the whole per-marker budget (see the engine notes in the README).
  // Where the marker's look on the last frame (its inner square, blur included) matches best
  // in this frame's search window, by normalised cross-correlation over every shift. Why not
  // KCF: its search area is bounded by its padding and damped by its cosine window, so a
  // displacement of two radii that the velocity uncertainty of a new marker allows falls
  // outside it; the exhaustive match costs ~1 ms and runs only while the prediction is
  // unreliable. False when no shift correlates well (the marker is hidden or changed look).
  // The marker's centre when its look (of half-size `half`, taken around `from`, rounded to
  // (cx, cy)) matches at shift (x, y) of a search over `area`.
  static Circle LookCentreAt(const cv::Rect& area, int half, const Circle& from, int cx, int cy,
                             int x, int y) {
    return Circle{area.x + x + half + (from.cx - cx), area.y + y + half + (from.cy - cy), from.r};
  }

  // True when a fast marker's look match is too weak to be its whole look and too far from its
  // prediction to be its smear changing (kMaxWeakLookOffPredictionRadii).
  static bool IsStrayWeakLook(const Track& t, const Circle& matched, double correlation) {
    return correlation < kWholeLookCorrelation &&
           Distance(matched, t.filter.circle()) > kMaxWeakLookOffPredictionRadii * t.marker_r;
  }

  bool MatchLastLook(const Track& t, Circle* matched, double* correlation) {
    if (t.look.empty() || t.search.area() == 0) return false;
    return MatchLook(t, t.look, t.look_centre, t.search, matched, correlation);
  }

  // Where `look` (a gray square around `from`) matches best with its centre inside `window`,
  // under the prediction of `t` (see MatchLastLook).
  bool MatchLook(const Track& t, const cv::Mat& look, const Circle& from, const cv::Rect& window,
                 Circle* matched, double* correlation) {
    const int half = look.cols / 2;
    const int cx = static_cast<int>(std::lround(from.cx));
    const int cy = static_cast<int>(std::lround(from.cy));
    const cv::Rect area = cv::Rect(window.x - half, window.y - half, window.width + 2 * half,
                                   window.height + 2 * half) &
                          cv::Rect(0, 0, frame_size.width, frame_size.height);
    if (area.width <= look.cols || area.height <= look.rows) return false;
    gray_lazy.Ensure(area);
    look_matcher.Match(gray(area), look, &match_scores);
    // The correlation is blind to contrast: an almost flat patch of background with a faint
    // shape of the marker's layout correlates well. So a shift's score also weighs the share of
    // the look's gray contrast its window holds (capped at 1: a brighter frame is not more
    // likely the marker). A veto of low-contrast windows instead changed which marker a look
    // match seeds at all, and with it the fits of the markers around a hidden one (fast preset,
    // seed 2019, frame 137: the only shift above kMinLookCorrelation of the hidden marker 0,
    // 42 px off its prediction at 0.024 of its look's contrast); as a weight it still ranks a
    // lone match first, and demotes a flat patch only against the marker itself. Measured on
    // the fast preset, seed 3, frame 1 (a new marker, 23 px from its start, prediction sigma
    // 20 px): the marker matched at 0.978 with 0.86 of its look's contrast, a clutter shape
    // 20 px below the start at 0.86 with 0.034 of it, and the prediction's Gaussian alone made
    // the flat one win and the look chain follow it (marker 2 lost to the end).
    // The window's variance comes from the matcher's integral images: the same value as
    // GrayVariance over gray at (area.x + x, area.y + y), without summing the window again.
    const double look_variance = GrayVariance(look, cv::Rect(0, 0, look.cols, look.rows));
    auto contrast_share = [&](int x, int y) {
      if (!(look_variance > 0)) return 1.0;
      const double variance = look_matcher.WindowVariance(x, y);
      return std::min(1.0, std::sqrt(variance / look_variance));
    };
    // The best shift under the prediction's Gaussian, not the best anywhere in the window:
    // another marker of the same look may be in it (a window this wide spans ~100 px).
    const Circle predicted = t.filter.circle();
    const double sigma_px = std::max(1.0, t.filter.PositionSigmaPx());
    const double offset_x = area.x + half + (from.cx - cx) - predicted.cx;
    const double offset_y = area.y + half + (from.cy - cy) - predicted.cy;
    double best = -1.0, best_weighted = 0.0;
    cv::Point at(-1, -1);
    for (int y = 0; y < match_scores.rows; ++y) {
      const float* row = match_scores.ptr<float>(y);
      const double ey = (y + offset_y) / sigma_px;
      for (int x = 0; x < match_scores.cols; ++x) {
        if (!(row[x] >= kMinLookCorrelation)) continue;
        const double ex = (x + offset_x) / sigma_px;
        double weighted = row[x] * std::exp(-0.5 * (ex * ex + ey * ey));
        // (the share is at most 1, so only a shift that could win is measured)
        if (weighted > best_weighted) weighted *= contrast_share(x, y);
        // Where another marker is expected, the match is that marker (markers look alike):
        // the marker's own look is sought elsewhere (a hidden marker's window spans both).
        if (weighted > best_weighted &&
            ExpectedOtherMarker(t, LookCentreAt(area, half, from, cx, cy, x, y)))
          continue;
        if (weighted > best_weighted) {
          best_weighted = weighted;
          best = row[x];
          at = cv::Point(x, y);
        }
      }
    }
    if (at.x < 0) return false;
    // The weight picks the peak, it must not move it: climb to the correlation's own maximum
    // (a broad peak times a narrow prior would drift toward the prediction, frame by frame).
    for (bool moved = true; moved;) {
      moved = false;
      cv::Point next = at;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const cv::Point q(at.x + dx, at.y + dy);
          if (q.x < 0 || q.y < 0 || q.x >= match_scores.cols || q.y >= match_scores.rows) continue;
          if (match_scores.at<float>(q) > match_scores.at<float>(next)) next = q;
        }
      }
      if (next != at) {
        at = next;
        moved = true;
      }
    }
    // A look that reaches the frame's edge is matched by a square pushed inside the frame,
    // and so it is off by what lies beyond (a marker leaving the frame): not a position.
    const int look_x = area.x + at.x, look_y = area.y + at.y;
    if (look_x <= 0 || look_y <= 0 || look_x + look.cols >= frame_size.width ||
        look_y + look.rows >= frame_size.height)
      return false;
    best = match_scores.at<float>(at);
    if (ExpectedOtherMarker(t, LookCentreAt(area, half, from, cx, cy, at.x, at.y)))
      return false;  // the climb reached the other marker's peak
    *correlation = best;
    // Sub-pixel peak by a parabola through the neighbours in each direction.
    auto vertex = [](float minus, float centre, float plus) {
      const double d = minus - 2.0 * centre + plus;
      return d < 0 ? std::clamp(0.5 * (minus - plus) / d, -0.5, 0.5) : 0.0;
    };
    double dx = 0.0, dy = 0.0;
    if (at.x > 0 && at.x + 1 < match_scores.cols)
      dx = vertex(match_scores.at<float>(at.y, at.x - 1), match_scores.at<float>(at.y, at.x),
                  match_scores.at<float>(at.y, at.x + 1));
    if (at.y > 0 && at.y + 1 < match_scores.rows)
      dy = vertex(match_scores.at<float>(at.y - 1, at.x), match_scores.at<float>(at.y, at.x),
                  match_scores.at<float>(at.y + 1, at.x));
    *matched = Circle{area.x + at.x + half + dx + (from.cx - cx),
                      area.y + at.y + half + dy + (from.cy - cy), from.r};
    return true;
  }

  // While the prediction is unreliable (a new marker's unknown velocity, a manoeuvre), a
  // marker whose rim the detector cannot fit (a streak of motion blur over clutter) but whose
  // look was found again is still measured: the match's centre, trusted to a quarter radius
  // (the matched square holds some background), and the last size. Coasting instead would
  // extrapolate a velocity that is not known yet, and lose the marker. The match must pass
  // the filter's gate like any measurement.
  bool MeasureByLook(Track* t, double time_s) {
    // A coasting marker's look is taken back only as near its prediction as a detection
    // would be (MeasurementCost's drift bound): farther, a look-alike is likelier.
    if (t->status == MarkerStatus::kPredicted) {
      const double coast_s = time_s - t->last_measured_time_s;
      if (Distance(*t->look_match, t->filter.circle()) >
          t->marker_r + options.coast_drift_px_s * coast_s)
        return false;
      // And only on a strong match: a marker still partly hidden matches weakly, and so do
      // pieces of background that the wide window of a coast takes in.
      if (t->look_correlation < kManoeuvreLookCorrelation) return false;
      // Nor while its prediction lies behind another marker: it is expected hidden there, so a
      // look found elsewhere is either the prediction off by more than that marker's radius
      // or a look-alike in the coast's wide window (in the touching-orbits test a panel's
      // corner 23 px away matched the hidden marker's smeared look at 0.80 and took it away
      // for good). A marker that did come out sooner is taken back by a fit of its rim, which
      // must still look like it and pass the gate (MeasurementCost).
      if (HiddenBehindOtherMarker(*t)) return false;
    }
    // Each look-only measurement stores the look it matched (StoreLook), and the next frame
    // matches that: nothing in such a chain keeps it on the marker, and a chain that slid onto
    // textured scenery matches itself there from then on (av1 at 20 fps: chains of up to 44
    // look-only frames on a cushion and a door's corner, one with its radius run down to
    // nothing). The marker's appearance (its disc mean against the frame's level) is updated
    // by fits of its rim only, so it anchors the chain: a look found where the disc does not
    // look like the marker is not the marker. (On the synthetic guards look-only chains are at
    // most 13 frames long, on the marker within 0.7 px, and their output did not change. The
    // marker's first look as the anchor changed nothing on av1.)
    if (!LooksLikeAtItsSize(*t, *t->look_match)) return false;
    // A fast marker's look found well beyond the gate is a turn the filter's noise level did
    // not allow for (the fit of its smeared rim was missed or gated out): the prediction is
    // redone at the manoeuvre level and the match gated again. A strong correlation is
    // asked for, as the wider gate must not take a look-alike.
    if (!UpdateByLook(t, true)) {
      if (!(t->look_is_fine && t->look_correlation >= kManoeuvreLookCorrelation &&
            t->filter.RaiseToManoeuvreNoise() && UpdateByLook(t, true)))
        return false;
    }
    // A look-only chain of a smeared marker drifts: each frame's look is matched to the last
    // frame's, which was stored where the filter then was, and the background the look's square
    // holds beside the streak moves with respect to the ball. The anchor, taken once on a whole
    // sharp disc, does not drift, and measures the position beside the chain as it does beside a
    // fit (step 5). (exits, seed 42: marker 1, a 9 px ball at 1 radius a frame over a bright
    // wheel rim, unfitted for 19 frames: the chain slid 3 px onto the rim, its anchor matched
    // 0.0-0.6 px from the truth on every one of those frames.)
    if (t->look_is_fine) UpdateBySmearedAnchor(t, *t->look_match, time_s - last_time_s);
    MarkMeasuredByLook(t, 0.5 * t->look_correlation, time_s);
    return true;
  }

  // The bookkeeping of a marker measured by a look match alone (MeasureByLook,
  // MeasureByDimAnchor), after its filter update.
  void MarkMeasuredByLook(Track* t, double quality, double time_s) {
    t->status = MarkerStatus::kMeasured;
    t->quality = quality;
    // A look match does not measure the radius (kLookRadiusSigmaPx), so the filter's radius
    // follows its own rate alone and can run through zero over a chain of look-only frames
    // (av1 at 20 fps: a ball's radius 12 -> -0.2 px in 20 frames); the tracker's next seed
    // must still be a circle.
    t->last_measured = t->filter.circle();
    t->last_measured.r = std::max(t->last_measured.r, kMinOutputRadiusPx);
    t->last_measured_time_s = time_s;
    UpdateTurnRate(t, time_s, !NearOtherMarker(*t, t->filter.circle()));
    StoreLook(t);
  }

  // A slow coasting marker's last look, searched for in its window: a marker the detector no
  // longer fits (its shaded limb as bright as the surface behind it, in a dark frame: the
  // refiner's rim support falls below its bar; lowlight preset, seed 3, the wrists' balls on a
  // light sleeve) still shows its whole look, which an occluder or a neighbour in front does
  // not. Only a whole look's correlation counts, and only while the prediction is sharp
  // (kTightCoastSigmaRadii): the window of a long coast spans other balls and clutter of the
  // marker's look (occlusion preset, seed 3: a marker hidden for 60 frames was "found" 36 px
  // from its prediction at 0.90).
  bool FindCoastingLook(Track* t) {
    // A marker whose last fit was a partial disc went behind something or out of the frame;
    // only one last fitted whole lost its fit to its rim, not to an occluder.
    if (!t->last_fit_whole) return false;
    if (t->filter.PositionSigmaPx() > kTightCoastSigmaRadii * t->marker_r) return false;
    Circle matched;
    double correlation = 0.0;
    if (!MatchLastLook(*t, &matched, &correlation) || correlation < kWholeLookCorrelation)
      return false;
    // On a prediction this sharp a marker that only lost its rim fit is where predicted.
    if (Distance(matched, t->filter.circle()) > kTightCoastSigmaRadii * t->marker_r) return false;
    // A marker going behind something still matches its whole last look at >= 0.9, slid a few
    // pixels toward its visible part (occlusion preset, seed 11, frame 156: marker 2, 65 %
    // visible, matched 5 px off and the update reversed its velocity). Its hidden part does not
    // follow the look's gain and offset: the same worst-quarter residual of the first look that
    // refuses partly hidden first-look matches (kMaxFirstLookQuadrantResidual) refuses it. A
    // marker whose first look is missing or dim (first_look_dim: lowlight preset, seed 3, every
    // coasting match) is left to the whole-last-fit and distance gates.
    if (!t->first_look_values.empty() && !t->first_look_dim &&
        FirstLookWorstQuadrantResidual(*t, Circle{matched.cx, matched.cy, t->marker_r}) >
            kMaxFirstLookQuadrantResidual)
      return false;
    t->look_match = matched;
    t->look_correlation = correlation;
    t->look_visibility = correlation;
    t->look_is_fine = false;
    return true;
  }

  // A dim, slow marker that no fit holds, measured by its anchor's look alone (position, and
  // radius by the look's scale): false when it is not dim, its prediction is not sharp
  // (kTightCoastSigmaRadii), the anchor is not matched as the marker's whole look
  // (kWholeLookCorrelation) or the match is gated out or does not look like the marker.
  // Why: on a dark frame the shaded limb of a ball over a surface as dark as it has no rim step
  // (a few gray levels), and a second lossy encode flattens what is left of it. Measured on the
  // lowlight preset, seed 3, re-encoded with libx264 crf 23: marker 4 (r 11.4 px, its disc 20..47
  // gray on an arm of 20..22) was fitted on 31..40 % of its rays on the original frames and
  // below the refiner's 30 % on the re-encoded ones from frame 9 on; its last look had been
  // chained through partial fits (FindCoastingLook asks for a whole last fit), so it coasted
  // 60 frames on a constant-velocity prediction of an arc and was lost for good (P@1 0.04).
  // Its anchor, the start's look, matched at 0.96..0.99 on every one of those frames, within
  // 0.5 px of the truth. The anchor is what a dim marker's fits are checked by anyway
  // (DimAnchorMeasurement), taken on a whole disc and never renewed from a biased estimate, so
  // a chain of such measurements does not drift as a chain of last looks does; a marker going
  // behind something no longer matches its whole look (kMinAnchorCorrelation's 0.71 at 30 %
  // hidden). The prediction must be sharp because markers look alike: on the occlusion preset
  // (seed 11, frame 177) a marker hidden for ~30 frames, coasting on a wide prediction, matched
  // its anchor at >= 0.9 on another marker coming out from behind the same occluder ~37 px from
  // it, and the two swapped identities (without this test: P@1 0.988 -> 0.902, 2 switches). With a
  // sharp prediction the match is searched for within about a radius of it
  // (AnchorMeasurementAround: 3 sigmas and a margin), where no other whole ball fits beside the
  // marker.
  bool MeasureByDimAnchor(Track* t, double time_s) {
    if (IsFast(*t, time_s - last_time_s)) return false;
    if (t->filter.PositionSigmaPx() > kTightCoastSigmaRadii * t->marker_r) return false;
    const Circle predicted = t->filter.circle();
    if (!IsDim(*t, Circle{predicted.cx, predicted.cy, t->marker_r})) return false;
    // A prediction behind another marker is expected hidden (as for MeasureByLook).
    if (HiddenBehindOtherMarker(*t)) return false;
    CircleMeasurement anchored;
    double correlation = 0.0;
    if (!DimAnchorMeasurement(*t, &anchored, &correlation) || correlation < kWholeLookCorrelation)
      return false;
    if (!LooksLikeAtItsSize(*t, anchored.circle)) return false;
    t->filter.Update(anchored, false);
    MarkMeasuredByLook(t, 0.5 * correlation, time_s);
    return true;
  }

  // Keeps the measured marker's look (blur included) for the next frames' MatchLastLook.
  void StoreLook(Track* t) {
    const Circle c = t->filter.circle();
    // A look with another marker in it (passing in front or behind) is not this marker's:
    // matched later, it would find the other one, or this one off-centre by the overlap. The
    // last clean look is kept (a marker without one yet takes what there is).
    if (!t->look.empty()) {
      for (const Track& other : tracks) {
        if (&other == t || other.status == MarkerStatus::kLost) continue;
        const Circle oc = other.filter.circle();
        if (Distance(oc, c) < std::max(c.r, t->marker_r) + std::max(oc.r, other.marker_r)) return;
      }
    }
    if (!CopyGraySquare(c, &t->look_storage, &t->look)) {
      t->look = cv::Mat();  // a marker at the border: its look is cut, not worth matching
      return;
    }
    t->look_centre = c;
    double sum = 0.0, squares = 0.0;
    for (int y = 0; y < t->look.rows; ++y) {
      const std::uint8_t* row = t->look.ptr<std::uint8_t>(y);
      for (int x = 0; x < t->look.cols; ++x) {
        sum += row[x];
        squares += static_cast<double>(row[x]) * row[x];
      }
    }
    const double n = static_cast<double>(t->look.total());
    const double mean = sum / n;
    t->look_contrast = std::sqrt(std::max(squares / n - mean * mean, 0.0));
  }

  // Keeps the look around `c` as the marker's anchor (see Track::anchor_look).
  void StoreAnchor(Track* t, const Circle& c) {
    if (CopyGraySquare(c, &t->anchor_look_storage, &t->anchor_look)) {
      t->anchor_centre = c;
      t->anchor_shared = false;
    }
  }

  // Takes marker `t`'s anchor again at `c`, this frame's fit, if it was shared
  // (Track::anchor_shared) and no other followed marker's disc reaches into the square now.
  // Why: the anchor is matched for the marker's life (renewed only from a sharp, bright, whole
  // fit), and a neighbour's pixels in it are matched with it. On exits seed 17, markers 0 and 1
  // overlapped on frame 0 (marker 1 over the up-left 7 % of marker 0); marker 0, smeared from
  // frame 1 on (7..8 px a frame, so never renewed), was placed by that anchor's match 1.4 px
  // left and 1.2 px up of its truth on every frame it was in view, moving right or left alike
  // (the refiner from its truth: within 0.2 px). At the fit, not at the filter's circle: at the
  // first clear frame (2) the filter was still 2.9 px off (frame 0's look, with marker 1 in it,
  // and frame 1's fit beside marker 1), the fit 0.7 px; taken at the filter's circle marker 0's
  // P@1 was 0.063, at the fit 0.953 (main 0.055). The cost: marker 1, which was in front and
  // whose Init anchor was clean, now matches an anchor of its fit (median 0.27 -> 0.51 px, P@1
  // 0.977 either way); the circles alone do not say which marker is in front.
  void RetakeSharedAnchor(Track* t, const Circle& c) {
    if (!t->anchor_shared) return;
    const cv::Rect square = GraySquareAround(c);
    for (const Track& other : tracks) {
      if (&other == t || !IsFollowed(other)) continue;
      if (DiscReachesSquare(other.filter.circle(), square)) return;
    }
    StoreAnchor(t, c);
  }

  // Keeps the disc of `c` as the marker's first look (Track::first_look_offsets), unless the
  // disc leaves the frame or holds a saturated pixel (kSaturatedGray).
  void StoreFirstLook(Track* t, const Circle& c) {
    t->first_look_offsets.clear();
    t->first_look_values.clear();
    if (!(c.r > 0)) return;
    const int half = static_cast<int>(std::ceil(c.r));
    const int x0 = static_cast<int>(std::lround(c.cx)) - half;
    const int y0 = static_cast<int>(std::lround(c.cy)) - half;
    const cv::Rect square(x0, y0, 2 * half + 1, 2 * half + 1);
    if ((square & cv::Rect(0, 0, frame_size.width, frame_size.height)) != square) return;
    gray_lazy.Ensure(square);
    const int stride = std::max(
        1, static_cast<int>(std::ceil(std::sqrt(CV_PI * c.r * c.r / kFirstLookMaxSamples))));
    for (int y = y0; y < y0 + square.height; y += stride) {
      const std::uint8_t* row = gray.ptr<std::uint8_t>(y);
      for (int x = x0; x < x0 + square.width; x += stride) {
        const cv::Point2d offset(x - c.cx, y - c.cy);
        if (offset.dot(offset) > c.r * c.r) continue;
        if (row[x] >= kSaturatedGray) {
          t->first_look_offsets.clear();
          t->first_look_values.clear();
          return;
        }
        t->first_look_offsets.push_back(offset);
        t->first_look_values.push_back(row[x]);
      }
    }
    t->first_look_r = c.r;
    t->look_blur_sigma_px = 0.0;
    t->look_blur_fits = 0;
  }

  // Keeps up marker `t`'s look blur (Track::look_blur_sigma_px) from the rim blur of fit `d`.
  static void MeasureLookBlur(Track* t, const CircleCandidate& d) {
    if (t->first_look_values.empty() || t->look_blur_fits >= kLookBlurFits || !d.refined ||
        !(d.edge_sigma_px > 0))
      return;
    ++t->look_blur_fits;
    t->look_blur_sigma_px += (d.edge_sigma_px - t->look_blur_sigma_px) / t->look_blur_fits;
  }

  // Correlation of marker `t`'s first look with this frame's disc of centre (cx, cy) and radius
  // scale * first_look_r (bilinear samples); kNoFirstLookCorrelation when that disc leaves the
  // frame or holds a saturated pixel.
  static constexpr double kNoFirstLookCorrelation = -2.0;
  double FirstLookCorrelation(const Track& t, double cx, double cy, double scale) const {
    internal::NccSums sums;
    for (std::size_t i = 0; i < t.first_look_values.size(); ++i) {
      const cv::Point2d& o = t.first_look_offsets[i];
      const double b = SampleGray(gray, cx + scale * o.x, cy + scale * o.y);
      if (b < 0 || b >= kSaturatedGray) return kNoFirstLookCorrelation;
      sums.Add(t.first_look_values[i], b);
    }
    return sums.Score();
  }

  // px: the blur to add to this frame so that, at scale s, it matches marker `t`'s first look:
  // the look holds the camera's blur sigma of its own frame, s sigma wide in this frame's
  // pixels, so the frame needs sigma sqrt(s^2 - 1) more (none at s <= 1, or while the look's
  // blur is not measured yet). None for a look taken on a dim start (first_look_dim): its
  // shaded limb sank into the noise of its frame, and matched where the marker is bright its
  // scale comes out 8-14 % large on a marker that did not grow (brightness seed 3, marker 4:
  // r +0.8..1.5 px), so s there is the look's own error, not growth; blurring by it cost that
  // marker P@1 0.829 -> 0.742 (brightness s3 0.942 -> 0.926, s2019 0.995 -> 0.993, s7 0.995 ->
  // 0.997).
  static double LookBlurMatchSigmaPx(const Track& t, double scale) {
    if (!(scale > 1.0) || t.first_look_dim) return 0.0;
    return t.look_blur_sigma_px * std::sqrt(scale * scale - 1.0);
  }

  // The circle where marker `t`'s first look, shifted and scaled, correlates best with this
  // frame, fitted from `start` (kFirstLookMaxIterations: the correlation of a shaded disc is
  // smooth and single-peaked within about a radius of its centre), and that correlation; false
  // when the marker has no first look, the fit leaves its bounds, or a disc it tried leaves the
  // frame or is saturated (a disc partly saturated is no longer a gain and offset away from
  // the look, and the fit would be drawn to the shifts that avoid its saturated pixels).
  bool FirstLookMatch(const Track& t, const Circle& start, Circle* matched,
                      double* correlation) const {
    if (t.first_look_values.empty() || !(start.r > 0)) return false;
    const double start_log_scale = std::log(start.r / t.first_look_r);
    const double widest_scale = std::exp(start_log_scale + kMaxAnchorScaleLogRatio);
    EnsureGrayAround(start.cx, start.cy,
                     start.r * (1.0 + std::exp(kMaxAnchorScaleLogRatio)) + 2.0 +
                         2.0 * LookBlurMatchSigmaPx(t, widest_scale));
    double cx = start.cx, cy = start.cy, log_scale = start_log_scale;
    // The gain and offset that map the disc at the start onto the look (the correlation's
    // invariants), refined with the centre and scale below.
    internal::NccSums sums;
    for (std::size_t i = 0; i < t.first_look_values.size(); ++i) {
      const cv::Point2d& o = t.first_look_offsets[i];
      const double b = SampleGray(gray, cx + start.r / t.first_look_r * o.x,
                                  cy + start.r / t.first_look_r * o.y);
      if (b < 0 || b >= kSaturatedGray) return false;
      sums.Add(t.first_look_values[i], b);
    }
    const double var_b = sums.sbb - sums.sb * sums.sb / sums.n;
    if (!(var_b > 0)) return false;
    double gain = (sums.sab - sums.sa * sums.sb / sums.n) / var_b;
    double offset = (sums.sa - gain * sums.sb) / sums.n;
    for (int iteration = 0; iteration < kFirstLookMaxIterations; ++iteration) {
      // Gauss-Newton on sum_i (a_i - gain I(c + s o_i) - offset)^2 over the centre c, ln s,
      // the gain and the offset, from the bilinear image and its gradient at the look's samples:
      // the look a regressed on the frame, whose residual is var(a) (1 - NCC^2) with var(a)
      // fixed, so its minimum is the correlation's peak (regressing the frame on the look
      // instead also rewards discs of less contrast: approach seed 2019 P@1 0.946, not 0.975).
      const double scale = std::exp(log_scale);
      const double blur_sigma_px = LookBlurMatchSigmaPx(t, scale);  // the same for every sample
      internal::LookNormalSums sums_of_samples;
      for (std::size_t i = 0; i < t.first_look_values.size(); ++i) {
        const cv::Point2d& o = t.first_look_offsets[i];
        double value = 0.0, gx = 0.0, gy = 0.0;
        if (!SampleBlurredGrayAndGradient(gray, cx + scale * o.x, cy + scale * o.y, blur_sigma_px,
                                          &value, &gx, &gy))
          return false;
        const double j[5] = {-gain * gx, -gain * gy, -gain * scale * (o.x * gx + o.y * gy), -value,
                             -1.0};
        const double residual = t.first_look_values[i] - gain * value - offset;
        sums_of_samples.Add(j, residual);
      }
      double lower[5][5] = {};  // the normal matrix's lower triangle
      double rhs_sums[5] = {};
      sums_of_samples.Get(lower, rhs_sums);
      Eigen::Matrix<double, 5, 5> normal;
      Eigen::Matrix<double, 5, 1> rhs;
      for (int r = 0; r < 5; ++r) {
        for (int c = 0; c <= r; ++c) normal(r, c) = normal(c, r) = lower[r][c];
        rhs(r) = rhs_sums[r];
      }
      const Eigen::LDLT<Eigen::Matrix<double, 5, 5>, Eigen::Lower> solver(normal);
      if (solver.info() != Eigen::Success) return false;
      Eigen::Matrix<double, 5, 1> step = solver.solve(rhs);
      if (!step.allFinite()) return false;
      // A trust region: the linearisation holds within about the image's blur.
      const double step_px = std::hypot(step(0), step(1));
      const double shrink = std::min({1.0, kFirstLookMaxStepPx / std::max(step_px, 1e-12),
                                      kFirstLookMaxLogStep / std::max(std::abs(step(2)), 1e-12)});
      cx += shrink * step(0);
      cy += shrink * step(1);
      log_scale += shrink * step(2);
      gain += shrink * step(3);
      offset += shrink * step(4);
      if (std::hypot(cx - start.cx, cy - start.cy) > start.r ||
          std::abs(log_scale - start_log_scale) > kMaxAnchorScaleLogRatio)
        return false;
      if (shrink * step_px < kFirstLookConvergedPx) break;
    }
    const double score = FirstLookCorrelation(t, cx, cy, std::exp(log_scale));
    if (score == kNoFirstLookCorrelation) return false;
    *matched = Circle{cx, cy, std::exp(log_scale) * t.first_look_r};
    *correlation = score;
    return true;
  }

  // Copies the gray (2r+1)-square around `c` into `out`, backed by the grow-only `storage`;
  // false, with `out` untouched, when the square leaves the frame.
  bool CopyGraySquare(const Circle& c, cv::Mat* storage, cv::Mat* out) {
    const cv::Rect square = GraySquareAround(c);
    if ((square & cv::Rect(0, 0, frame_size.width, frame_size.height)) != square) return false;
    *out = internal::ScratchMat(storage, square.size(), CV_8U);
    gray_lazy.Ensure(square);
    gray(square).copyTo(*out);
    return true;
  }

  // Measures marker `t`'s first look against `fit`, a well-supported fit of it (see
  // kFirstLookCalibrationSamples); once enough such offsets agree, corrects the look by them;
  // once calibrated, keeps up how far its matches are from such fits
  // (kMaxFirstLookDisagreementPx).
  void CalibrateFirstLook(Track* t, const Circle& fit) {
    if (t->first_look_values.empty()) return;
    Circle matched;
    double correlation = 0.0;
    if (!FirstLookMatch(*t, fit, &matched, &correlation) || correlation < kWholeLookCorrelation)
      return;
    const double scale = matched.r / t->first_look_r;
    if (t->first_look_calibrated) {
      // Where the look and a well-supported fit disagree by more than either errs, the look's
      // circle is not where the marker was (kMaxFirstLookDisagreementPx).
      t->first_look_agreement.Add(std::hypot(matched.cx - fit.cx, matched.cy - fit.cy));
      return;
    }
    const int k = t->first_look_sample_count++;
    t->first_look_offset_samples[k] =
        cv::Point2d((matched.cx - fit.cx) / scale, (matched.cy - fit.cy) / scale);
    t->first_look_log_scale_samples[k] = std::log(matched.r / fit.r);
    if (t->first_look_sample_count < kFirstLookCalibrationSamples) return;
    t->first_look_sample_count = 0;
    std::array<double, kFirstLookCalibrationSamples> xs, ys, spread;
    for (int i = 0; i < kFirstLookCalibrationSamples; ++i) {
      xs[i] = t->first_look_offset_samples[i].x;
      ys[i] = t->first_look_offset_samples[i].y;
    }
    const cv::Point2d median_offset(MedianOf(&xs), MedianOf(&ys));
    for (int i = 0; i < kFirstLookCalibrationSamples; ++i) {
      const cv::Point2d d = t->first_look_offset_samples[i] - median_offset;
      spread[i] = std::hypot(d.x, d.y);
    }
    if (MedianOf(&spread) > kFirstLookMaxOffsetSpreadRadii * t->first_look_r) return;
    std::array<double, kFirstLookCalibrationSamples> log_scales = t->first_look_log_scale_samples;
    const double log_scale_bias = MedianOf(&log_scales);
    // A match at centre p and scale s of a look whose circle was off by o (in its own px) finds
    // the marker at p - s o: the look's offsets, taken from that circle, shift by o.
    for (cv::Point2d& offset : t->first_look_offsets) offset += median_offset;
    t->first_look_r /= std::exp(log_scale_bias);
    t->first_look_calibrated = true;
  }

  template <std::size_t N>
  static double MedianOf(std::array<double, N>* values) {
    std::nth_element(values->begin(), values->begin() + N / 2, values->end());
    return (*values)[N / 2];
  }

  // The residual of marker `t`'s first look, fitted by gain and offset to this frame's disc `c`
  // as a whole, in the quarter of the disc (by the signs of the offsets from its centre) where it
  // is largest: its RMS as a share of the disc's gray standard deviation
  // (kMaxFirstLookQuadrantResidual). Large (1e9) when the disc is flat or leaves the frame.
  double FirstLookWorstQuadrantResidual(const Track& t, const Circle& c) const {
    const double scale = c.r / t.first_look_r;
    std::array<internal::NccSums, 4> quadrants;
    for (std::size_t i = 0; i < t.first_look_values.size(); ++i) {
      const cv::Point2d& o = t.first_look_offsets[i];
      const double b = SampleGray(gray, c.cx + scale * o.x, c.cy + scale * o.y);
      if (b < 0) return 1e9;
      quadrants[(o.x >= 0 ? 1 : 0) + (o.y >= 0 ? 2 : 0)].Add(t.first_look_values[i], b);
    }
    internal::NccSums all;
    for (const internal::NccSums& q : quadrants) {
      all.sa += q.sa, all.sb += q.sb, all.saa += q.saa, all.sbb += q.sbb, all.sab += q.sab;
      all.n += q.n;
    }
    const double var_a = all.n > 0 ? all.saa - all.sa * all.sa / all.n : 0.0;
    const double var_b = all.n > 0 ? all.sbb - all.sb * all.sb / all.n : 0.0;
    if (!(var_a > 0) || !(var_b > 0)) return 1e9;
    // The least-squares b ~ gain a + offset over the whole disc, and each quarter's sum of
    // squared residuals from its own sums.
    const double gain = (all.sab - all.sa * all.sb / all.n) / var_a;
    const double offset = (all.sb - gain * all.sa) / all.n;
    double worst_mean_square = 0.0;
    for (const internal::NccSums& q : quadrants) {
      if (!(q.n > 0)) continue;
      const double squares = q.sbb - 2.0 * gain * q.sab - 2.0 * offset * q.sb +
                             gain * gain * q.saa + 2.0 * gain * offset * q.sa +
                             q.n * offset * offset;
      worst_mean_square = std::max(worst_mean_square, squares / q.n);
    }
    return std::sqrt(worst_mean_square / (var_b / all.n));
  }

  // Marker `t`'s position and radius by its first look (FirstLookMatch from `start`), as a
  // measurement; false when it has none, it is not found whole (kWholeLookCorrelation) or the
  // match lies outside the filter's gate.
  bool FirstLookMeasurement(const Track& t, const Circle& start, CircleMeasurement* m) const {
    if (!t.first_look_calibrated || t.first_look_agreement.Refuses(kMaxFirstLookDisagreementPx))
      return false;
    double correlation = 0.0;
    if (!FirstLookMatch(t, start, &m->circle, &correlation) ||
        correlation < kWholeLookCorrelation ||
        FirstLookWorstQuadrantResidual(t, m->circle) > kMaxFirstLookQuadrantResidual)
      return false;
    m->position_sigma_px = kFirstLookSigmaPerScale * std::max(1.0, m->circle.r / t.first_look_r);
    m->radius_sigma_px = kAnchorScaleSigmaRadii * m->circle.r;
    return t.filter.Gate(*m);
  }

  // The position of dim marker `t` by its anchor's look, matched near the prediction, and its
  // radius by the scale of that look (AnchorScaleAt; left to the filter when it has no peak),
  // as a measurement; false when the anchor is missing, of another scale, or not found.
  // `correlation` (optional) receives the match's.
  bool DimAnchorMeasurement(const Track& t, CircleMeasurement* m, double* correlation = nullptr) {
    if (!AnchorMeasurementAround(t, t.filter.circle(), m, correlation) || !t.filter.Gate(*m))
      return false;
    const double scale = AnchorScaleAt(t, m->circle);
    if (scale > 0) {
      m->circle.r = scale * t.anchor_centre.r;
      m->radius_sigma_px = kAnchorScaleSigmaRadii * m->circle.r;
    }
    return true;
  }

  // The marker's scale relative to its anchor's look, centred at `at`: the scale s at which
  // the frame, sampled at s times the anchor's offsets from its centre, correlates best with
  // the anchor (a parabola through the best of kAnchorScaleSteps scales and its neighbours,
  // in ln s); 0 when the best lies at the end of the scales searched (no peak inside) or the
  // frame cannot be sampled. Why: a dim marker's fits are biased small, consistently (its
  // dark limb sinks into the background), and the filter follows them down (lowlight
  // preset, seed 11: 12 -> 6.4 px in 100 frames; its anchor's look was then refused at that
  // scale, kMaxAnchorScaleLogRatio, and the lit cap's fits carried the centre 2-5 px towards
  // the light). A sphere under the same light looks the same at any size: its look's scale is
  // the unbiased measure of its radius, as its look's shift is of its position.
  double AnchorScaleAt(const Track& t, const Circle& at) const {
    const cv::Mat& look = t.anchor_look;
    const int half = look.cols / 2;
    const double ox = std::lround(t.anchor_centre.cx) - half - t.anchor_centre.cx;
    const double oy = std::lround(t.anchor_centre.cy) - half - t.anchor_centre.cy;
    const double s0 = std::max(at.r, 0.5) / std::max(t.anchor_centre.r, 0.5);
    const double reach = s0 * std::exp(kAnchorScaleStep * kAnchorScaleSteps) * (half + 1.5) * 1.5;
    EnsureGrayAround(at.cx, at.cy, reach);
    double scores[2 * kAnchorScaleSteps + 1];
    int best = -1;
    for (int k = -kAnchorScaleSteps; k <= kAnchorScaleSteps; ++k) {
      const double s = s0 * std::exp(kAnchorScaleStep * k);
      internal::NccSums sums;
      for (int y = 0; y < look.rows; ++y) {
        const std::uint8_t* row = look.ptr<std::uint8_t>(y);
        for (int x = 0; x < look.cols; ++x) {
          const double b = SampleGray(gray, at.cx + s * (x + ox), at.cy + s * (y + oy));
          if (b < 0) return 0.0;
          sums.Add(row[x], b);
        }
      }
      const double ncc = sums.Score();
      scores[k + kAnchorScaleSteps] = ncc;
      if (best < 0 || ncc > scores[best]) best = k + kAnchorScaleSteps;
    }
    if (best <= 0 || best >= 2 * kAnchorScaleSteps) return 0.0;
    const double l = scores[best - 1], c = scores[best], r = scores[best + 1];
    const double curvature = l - 2 * c + r;
    const double offset = curvature < 0 ? std::clamp(0.5 * (l - r) / curvature, -0.5, 0.5) : 0.0;
    return s0 * std::exp(kAnchorScaleStep * (best - kAnchorScaleSteps + offset));
  }
  // The anchor's match over its inner disc only (kAnchorDiscShare), by normalised
  // cross-correlation at integer shifts within kAnchorDiscReachPx of the square's match
  // `square` and a parabola through the best one's neighbours; false when the best lies at
  // the end of the shifts searched or the shifted disc leaves the frame.
  bool MatchAnchorDisc(const Track& t, const Circle& square, Circle* matched) const {
    const cv::Mat& look = t.anchor_look;
    const int half = look.cols / 2;
    const int ax = static_cast<int>(std::lround(t.anchor_centre.cx));
    const int ay = static_cast<int>(std::lround(t.anchor_centre.cy));
    // The look's pixel (x, y) shows the frame's (x, y) + (ax - half, ay - half) + shift.
    const int sx0 = static_cast<int>(std::lround(square.cx - t.anchor_centre.cx));
    const int sy0 = static_cast<int>(std::lround(square.cy - t.anchor_centre.cy));
    const int reach = kAnchorDiscReachPx;
    const cv::Rect covered(ax - half + sx0 - reach, ay - half + sy0 - reach, look.cols + 2 * reach,
                           look.rows + 2 * reach);
    if ((covered & cv::Rect(0, 0, frame_size.width, frame_size.height)) != covered) return false;
    gray_lazy.Ensure(covered);
    const double disc_r = kAnchorDiscShare * half;
    const double fx = ax - t.anchor_centre.cx, fy = ay - t.anchor_centre.cy;
    constexpr int kSide = 2 * kAnchorDiscReachPx + 1;
    double scores[kSide][kSide];
    for (int dy = -reach; dy <= reach; ++dy) {
      for (int dx = -reach; dx <= reach; ++dx) {
        internal::NccSums sums;
        for (int y = 0; y < look.rows; ++y) {
          const double ey = y - half + fy;
          const std::uint8_t* look_row = look.ptr<std::uint8_t>(y);
          const std::uint8_t* frame_row = gray.ptr<std::uint8_t>(ay - half + sy0 + dy + y);
          for (int x = 0; x < look.cols; ++x) {
            const double ex = x - half + fx;
            if (ex * ex + ey * ey > disc_r * disc_r) continue;
            sums.Add(look_row[x], frame_row[ax - half + sx0 + dx + x]);
          }
        }
        scores[dy + reach][dx + reach] = sums.Score();
      }
    }
    int bx = 0, by = 0;
    for (int y = 0; y < kSide; ++y)
      for (int x = 0; x < kSide; ++x)
        if (scores[y][x] > scores[by][bx]) bx = x, by = y;
    if (bx == 0 || by == 0 || bx == kSide - 1 || by == kSide - 1) return false;
    auto vertex = [](double minus, double centre, double plus) {
      const double d = minus - 2.0 * centre + plus;
      return d < 0 ? std::clamp(0.5 * (minus - plus) / d, -0.5, 0.5) : 0.0;
    };
    *matched = square;
    matched->cx = t.anchor_centre.cx + sx0 + (bx - reach) +
                  vertex(scores[by][bx - 1], scores[by][bx], scores[by][bx + 1]);
    matched->cy = t.anchor_centre.cy + sy0 + (by - reach) +
                  vertex(scores[by - 1][bx], scores[by][bx], scores[by + 1][bx]);
    return true;
  }

  // The anchor's match searched for around `around` (ungated); `match_correlation` (optional)
  // receives its correlation.
  bool AnchorMeasurementAround(const Track& t, const Circle& around, CircleMeasurement* m,
                               double* match_correlation = nullptr) {
    if (t.anchor_look.empty() || t.anchor_shared) return false;
    const Circle predicted = t.filter.circle();
    // Its scale is the marker's whole-disc size's, not the filter's radius: that follows a dim
    // marker's fits of the lit cap (brightness seed 11, marker 0 of r 12.3 px: 10.8 -> 8.6 px
    // within a dozen frames), and the anchor, still matched within 0.5 px, was then refused as
    // of another scale while the fits were 2-4 px off.
    if (std::abs(std::log(std::max(t.marker_r, 0.5) / std::max(t.anchor_centre.r, 0.5))) >
        kMaxAnchorScaleLogRatio)
      return false;
    const double reach_px = 3.0 * t.filter.PositionSigmaPx() + kAnchorSearchMarginPx;
    const cv::Rect window = SearchWindow(around.cx, around.cy, reach_px, frame_size);
    Circle matched;
    double correlation = 0.0;
    if (window.area() == 0 ||
        !MatchLook(t, t.anchor_look, t.anchor_centre, window, &matched, &correlation) ||
        correlation < kMinAnchorCorrelation)
      return false;
    m->circle = matched;
    m->circle.r = predicted.r;
    m->position_sigma_px = kLookPositionSigmaPx;
    m->radius_sigma_px = kLookRadiusSigmaPx;
    if (match_correlation) *match_correlation = correlation;
    return true;
  }

  // A smeared marker's AnchorMeasurementAround, its centre moved to its inner disc's match
  // (MatchAnchorDisc) where the two differ by more than kAnchorDiscDisagreementPx.
  bool DiscCorrectedAnchorMeasurementAround(const Track& t, const Circle& around,
                                            CircleMeasurement* m) {
    if (!AnchorMeasurementAround(t, around, m)) return false;
    Circle disc_matched;
    if (MatchAnchorDisc(t, m->circle, &disc_matched) &&
        Distance(disc_matched, m->circle) > kAnchorDiscDisagreementPx) {
      m->circle.cx = disc_matched.cx;
      m->circle.cy = disc_matched.cy;
    }
    return true;
  }

  // A smeared marker's anchor, matched around `around` (DiscCorrectedAnchorMeasurementAround),
  // updates the filter's position if it passes the gate; false when the marker travels too far
  // a frame for its anchor (kMaxAnchorTravelRadii), has none, or the match fails or is gated out.
  bool UpdateBySmearedAnchor(Track* t, const Circle& around, double dt_s) {
    CircleMeasurement anchored;
    if (t->filter.velocity_px_s().norm() * dt_s > kMaxAnchorTravelRadii * around.r ||
        !DiscCorrectedAnchorMeasurementAround(*t, around, &anchored) || !t->filter.Gate(anchored))
      return false;
    t->filter.Update(anchored, false);
    return true;
  }

  // Updates the filter's position with this frame's look match (the radius is left to the
  // filter: a match does not measure it). With `gate`, refused outside the filter's gate.
  bool UpdateByLook(Track* t, bool gate) {
    CircleMeasurement m;
    m.circle = *t->look_match;
    m.circle.r = t->filter.circle().r;
    // A match is as sharp as the look has contrast over the noise: kLookPositionSigmaPx was
    // measured on well-lit streaks; a dim look (a near-black frame of the brightness preset,
    // where a 3 px slip trusted to 0.4 px set a velocity that carried the marker out of reach)
    // is trusted less, down to a quarter radius.
    const double dimness = kWellLitLookContrast / std::max(t->look_contrast, 1.0);
    m.position_sigma_px = std::clamp(kLookPositionSigmaPx * dimness, kLookPositionSigmaPx,
                                     std::max(kLookPositionSigmaPx, 0.25 * m.circle.r));
    m.radius_sigma_px = kLookRadiusSigmaPx;
    if (gate && !t->filter.Gate(m)) return false;
    // A shift of the whole look is the sharpest evidence of a manoeuvre there is.
    t->filter.Update(m, true);
    return true;
  }

  // px: how far from the marker's centre MarkerTracker::Init reads a frame for a marker of
  // radius r_px: KCF's window (padding radii) and the point tracker's patch (patch_size / 2
  // in normalised radii), plus the bilinear neighbours; the tracker keeps its radius at least
  // min_radius_px.
  double TrackerSeedReachPx(double r_px) const {
    const MarkerTracker::Options& o = options.tracking;
    const double r = std::max(std::abs(r_px), o.min_radius_px);
    const double points_half = 0.5 * o.points.patch_size / o.points.normalized_radius_px;
    return std::max(o.kcf.padding, points_half) * r + 2.0;
  }
  // px: how far from the search centre MarkerTracker::Update may read: KCF's detection and
  // each refinement pass move its window by up to its half side, the points' patch lies
  // around KCF's result, and the deferred learning samples a window around the final
  // estimate at up to max_scale_step times the radius. Twice the points' patch leaves room
  // for their fitted centre; rare (a marker whose window held no candidate).
  double TrackerUpdateReachPx(double r_px) const {
    const MarkerTracker::Options& o = options.tracking;
    const double r = std::max(std::abs(r_px), o.min_radius_px);
    const double points_half = 0.5 * o.points.patch_size / o.points.normalized_radius_px;
    const double kcf_moves = (2.0 + o.kcf.refine_passes) * o.kcf.padding;
    return (kcf_moves * o.points.max_scale_step + 2.0 * points_half) * r + 4.0;
  }
  // Before this frame goes: the regions the next frame's TrackFromLastFrame may seed the
  // tracker from (as prev_gray), around each measured marker.
  void EnsureTrackerSeeds() const {
    if (!options.use_tracker) return;
    for (const Track& t : tracks) {
      if (t.status != MarkerStatus::kMeasured) continue;
      EnsureGrayAround(t.last_measured.cx, t.last_measured.cy,
                       TrackerSeedReachPx(t.last_measured.r));
    }
  }

  // KCF + LK seeded on last frame's detected circle, followed into this frame; false when
  // the tracker lost it.
  bool TrackFromLastFrame(Track* t, Circle* tracked) {
    if (prev_gray.empty()) return false;
    t->tracker.Init(prev_gray, t->last_measured);  // its region: EnsureTrackerSeeds
    const Circle predicted = t->filter.circle();
    EnsureGrayAround(predicted.cx, predicted.cy, TrackerUpdateReachPx(t->last_measured.r));
    const TrackResult tr = t->tracker.Update(gray, cv::Point2d(predicted.cx, predicted.cy));
    if (tr.status != TrackStatus::kTracking) return false;
    *tracked = tr.estimate;
    if (!(tracked->r > 0)) tracked->r = predicted.r;
    return true;
  }

  int TrackAndDetectAgain(const cv::Mat& frame, int index, double time_s) {
    Track& t = tracks[index];
    if (t.status != MarkerStatus::kMeasured) return -1;
    if (!TrackFromLastFrame(&t, &t.estimate)) return -1;
    const double half = options.search_radius_scale * t.estimate.r;
    t.search = SearchWindow(t.estimate.cx, t.estimate.cy, half, frame_size);
    if (t.search.area() == 0) return -1;
    roi_candidates.clear();
    DetectorFor(t, time_s - last_time_s)
        ->Detect(frame, gray, t.search, t.estimate, std::max(0.5, 0.25 * t.estimate.r),
                 &roi_candidates, &gray_lazy);
    int best = -1;
    double best_cost = kForbiddenCost;
    for (std::size_t c = 0; c < roi_candidates.size(); ++c) {
      const CircleCandidate& d = roi_candidates[c];
      if (InsideFraction(d.circle) < options.min_inside_fraction) continue;
      if (NearOtherTrack(index, d.circle) || TakenByOtherTrack(index, d.circle)) continue;
      const double cost_c = MeasurementCost(t, d, time_s);
      if (cost_c < best_cost) {
        best_cost = cost_c;
        best = static_cast<int>(c);
      }
    }
    if (best < 0) return -1;
    candidates.push_back({roi_candidates[best], index});
    return static_cast<int>(candidates.size()) - 1;
  }

  // Whether candidate `c` lies where another followed marker is expected: where one measured
  // on the last frame is, or where a hidden one nearer than `self` comes out again.
  bool ExpectedOtherMarker(const Track& self, const Circle& c) const {
    const double own_distance = Distance(self.filter.circle(), c);
    const auto measured_or_nearer = [&](const Track& other) {
      return IsMeasured(other) ||
             (IsFollowed(other) && Distance(other.filter.circle(), c) < own_distance);
    };
    return OtherTrackWithin(self, c, measured_or_nearer, [&](const Track& other) {
      return options.min_separation_radii *
             std::max({other.filter.circle().r, other.marker_r, c.r});
    });
  }

  static bool IsMeasured(const Track& t) { return t.status == MarkerStatus::kMeasured; }
  static bool IsFollowed(const Track& t) { return t.status != MarkerStatus::kLost; }
  // px: how far a marker's disc reaches for the neighbour tests: the filter's radius or, if
  // larger, the marker's whole-disc radius (marker_r).
  static double DiscRadiusPx(const Track& t) { return std::max(t.filter.circle().r, t.marker_r); }

  // Whether the filter's centre of a track other than `self` for which `counts(other)` holds
  // lies within `reach_px(other)` of the centre of `c`.
  template <typename Counts, typename ReachPx>
  bool OtherTrackWithin(const Track& self, const Circle& c, Counts counts, ReachPx reach_px) const {
    for (const Track& other : tracks) {
      if (&other == &self || !counts(other)) continue;
      if (Distance(other.filter.circle(), c) < reach_px(other)) return true;
    }
    return false;
  }

  // Whether the prediction of `self` puts its centre inside the disc of another marker that is
  // measured (on this frame, or on the last one if not yet updated): that marker is in front
  // of it, since a hidden marker is not measured.
  bool HiddenBehindOtherMarker(const Track& self) const {
    return OtherTrackWithin(self, self.filter.circle(), IsMeasured, DiscRadiusPx);
  }

  // Whether circle `c` of marker `self` lies so near another followed marker's disc that the
  // other's rim and look bias its measurement (kNeighbourBiasRadii).
  bool NearOtherMarker(const Track& self, const Circle& c) const {
    const double own_r_px = std::max(c.r, self.marker_r);
    return OtherTrackWithin(self, c, IsFollowed, [own_r_px](const Track& other) {
      return kNeighbourBiasRadii * (own_r_px + DiscRadiusPx(other));
    });
  }

  // The same disc seen again by the tracker's window may already be another marker's
  // measurement of this frame (a hidden marker's window over a visible one).
  bool TakenByOtherTrack(int index, const Circle& c) const {
    for (std::size_t j = 0; j < assignment.size() && j < tracks.size(); ++j) {
      if (static_cast<int>(j) == index || assignment[j] < 0) continue;
      const Circle& taken_c = candidates[assignment[j]].detection.circle;
      if (Distance(taken_c, c) < 0.5 * std::max(std::max(taken_c.r, c.r), 1.0)) return true;
    }
    return false;
  }

  // Whether circle `c`, a candidate for track `index`, lies within the separation another
  // followed marker keeps from it.
  bool NearOtherTrack(int index, const Circle& c) const {
    return OtherTrackWithin(tracks[index], c, IsFollowed, [&](const Track& other) {
      return options.min_separation_radii * std::max(other.filter.circle().r, c.r);
    });
  }

  void Step(const cv::Mat& frame, double time_s) {
    std::swap(gray_lazy, prev_gray_lazy);
    gray_lazy.Begin(frame);
    gray = gray_lazy.image();
    prev_gray = prev_gray_lazy.image();
    frame_level = FrameLevelOfFrame(frame);
    rim_contrast_cache.clear();
    candidates.clear();
    bool any_lost = false;

    // 1: predict every marker first (a marker's look search avoids where the others are
    // expected on this frame, MatchLastLook).
    for (Track& t : tracks) {
      t.filter.Predict(time_s, TurnAcceleration(t, time_s - last_time_s));
      // A fast marker that was not measured on the last frame may have turned harder than its
      // turn rate says (its last measurements were of a partly hidden disc, its arc bends):
      // no innovation can show that while it coasts, so the prediction admits the manoeuvre
      // level of acceleration at once.
      if (t.status == MarkerStatus::kPredicted && IsFast(t, time_s - last_time_s))
        t.filter.RaiseToManoeuvreNoise();
    }
    // 2-3: track and detect in each marker's window.
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      Track& t = tracks[i];
      if (t.status == MarkerStatus::kLost) {
        any_lost = true;
        continue;
      }
      const double sigma_px = t.filter.PositionSigmaPx();
      t.estimate = t.filter.circle();
      // A coasting marker is searched for at its whole-disc size: the filter's radius keeps
      // the radius velocity of the last detections, and those of a marker going behind
      // something are partial discs shrinking with what still shows (on the occlusion
      // preset the prior fell to a third of the marker while it was hidden, and the
      // refinement then fitted its highlight instead of the marker coming out again).
      if (t.status == MarkerStatus::kPredicted) t.estimate.r = t.marker_r;
      double half = std::min(options.max_search_half_px,
                             std::max(options.search_radius_scale * t.estimate.r,
                                      t.estimate.r + options.search_sigmas * sigma_px));
      if (t.status == MarkerStatus::kPredicted) {
        // Candidates beyond the coast's drift are refused anyway (MeasurementCost).
        const double coast_s = time_s - t.last_measured_time_s;
        half = std::min(half, 2.0 * t.last_measured.r + options.coast_drift_px_s * coast_s);
      }
      t.search = SearchWindow(t.estimate.cx, t.estimate.cy, half, frame_size);
      t.look_match.reset();
      t.look_visibility = -1.0;
      Circle prior = t.estimate;
      double prior_sigma_px = std::max(sigma_px, 0.5);
      // A prediction uncertain by more than a fraction of the radius (a new marker whose
      // velocity is unknown, a manoeuvre) is no place to seed the fit from: seeded a radius
      // or more off, the refinement settles on a partial rim, and a prior that wide does not
      // rank candidates. The marker's look, found again over the whole window (blur
      // included), checks the fit then (MatchLastLook, and the veto in step 5).
      const bool fast = IsFast(t, time_s - last_time_s);
      // A fast marker's look is also searched for while it coasts: it is where a missed fit
      // of a smeared rim is bridged (a coasting prediction on a turn is off by pixels a frame).
      if (options.use_tracker && ((t.status == MarkerStatus::kMeasured &&
                                   sigma_px > options.look_prior_sigma_radii * t.estimate.r) ||
                                  (t.status != MarkerStatus::kLost && fast))) {
        Circle matched;
        double correlation = 0.0;
        const bool found = MatchLastLook(t, &matched, &correlation);
        t.look_visibility = found ? correlation : 0.0;
        const bool taken = found && !(fast && IsStrayWeakLook(t, matched, correlation));
        if (taken) {
          // A fast marker's fit is seeded from the match, loosely: the fit is fused with the
          // match, so it must not lean on it. A slow marker's fit keeps the filter's prior
          // (a sharp disc's fit does not need the help, and the match only vetoes a fit
          // far from it).
          if (fast) {
            prior = matched;
            prior_sigma_px = std::max(kLookPositionSigmaPx, 0.25 * matched.r);
          }
          t.look_match = matched;
          t.look_correlation = correlation;
          t.look_is_fine = fast;
        }
      }
      // A coasting marker's window grows with the coast; once wide, Hough there looks only
      // for the marker's radii. A measured marker's wide window (a new marker's unknown
      // velocity) lasts a few frames, and its fit there seeds the velocity: it keeps every
      // proposal (on the exits preset, proposing from a downscaled window there moved a new
      // fast marker's first fits by 2 px).
      MarkerDetector* search_detector = DetectorFor(t, time_s - last_time_s);
      if (t.status == MarkerStatus::kPredicted)
        search_detector = SearchDetector(search_detector, t.search, t.marker_r);
      DetectIn(search_detector, frame, t.search, prior, prior_sigma_px, static_cast<int>(i));
    }
    // Lost markers are searched for every few frames (a search costs milliseconds): in a
    // window widening around where each was lost, or in the whole frame once a window would
    // be that large.
    if (any_lost) SearchFrameBorders(frame, time_s);
    if (any_lost && ++frames_since_full_search >= options.full_frame_search_interval) {
      frames_since_full_search = 0;
      bool whole_frame = false;
      for (std::size_t i = 0; i < tracks.size(); ++i) {
        Track& t = tracks[i];
        // A marker out of the frame is searched for along the border (SearchFrameBorders).
        if (t.status != MarkerStatus::kLost || t.left_frame) continue;
        const double reach = ReachPx(t, time_s);
        if (reach >= options.max_search_half_px) {
          whole_frame = true;
          continue;
        }
        t.search = SearchWindow(t.lost_anchor.cx, t.lost_anchor.cy, reach, frame_size);
        DetectIn(SearchDetector(&full_frame_detector, t.search, t.lost_anchor.r), frame, t.search,
                 t.lost_anchor, std::max(reach, 1.0), static_cast<int>(i));
      }
      if (whole_frame) FullFrameCandidates(frame);
    }

    // 4: assign candidates to the followed markers on the Mahalanobis cost.
    const int rows = static_cast<int>(tracks.size());
    const int cols = static_cast<int>(candidates.size());
    internal::AssignScratch(&cost, static_cast<std::size_t>(rows) * cols, kForbiddenCost);
    for (int r = 0; r < rows; ++r) {
      const Track& t = tracks[r];
      if (t.status == MarkerStatus::kLost) continue;
      for (int c = 0; c < cols; ++c) {
        cost[r * cols + c] = MeasurementCost(t, candidates[c].detection, time_s);
      }
    }
    solver.Solve(cost, rows, cols, &assignment);
    LeaveAmbiguousTakeBacksOut(rows, cols);
    if (options.use_tracker) {
      for (int r = 0; r < rows; ++r) {
        if (tracks[r].status != MarkerStatus::kLost && assignment[r] < 0) {
          assignment[r] = TrackAndDetectAgain(frame, r, time_s);
        }
      }
    }
    internal::AssignScratch(&taken, candidates.size(), 0);
    for (int r = 0; r < rows; ++r) {
      if (assignment[r] >= 0) taken[assignment[r]] = 1;
    }

    ResolveOverlappingMeasurements(rows);

    // 5: update, coast or lose.
    for (int r = 0; r < rows; ++r) {
      Track& t = tracks[r];
      if (t.status == MarkerStatus::kLost) continue;
      // A coasting marker keeps its whole-disc size: the radius velocity of the partial discs
      // before the gap (which FillResult already does not extrapolate) must not set the prior
      // of its next measurement, by fit or by look (on the fast preset a marker came back from
      // behind another with a 15 px prior for its 12 px disc, and its fits and look followed).
      if (t.status == MarkerStatus::kPredicted)
        t.filter.ResetRadius(t.marker_r, std::max(options.min_position_sigma_px,
                                                  kWholeDiscRadiusChange * t.marker_r));
      // While the prediction is unreliable, a fit far from where the marker's look was found
      // again is a partial rim or another object (the prior was too wide to rank them).
      if (assignment[r] >= 0 && t.look_match && !t.look_is_fine &&
          t.look_correlation >= kManoeuvreLookCorrelation &&
          Distance(candidates[assignment[r]].detection.circle, *t.look_match) >
              kMaxFitToLookRadii * t.look_match->r) {
        assignment[r] = -1;
      }
      if (assignment[r] >= 0) {
        const CircleCandidate& d = candidates[assignment[r]].detection;
        // A partial disc's radius says how much of the marker shows, not how big it is.
        const bool whole_disc = IsWholeDisc(t, d.circle);
        t.last_fit_whole = whole_disc && RimInsideShare(d.circle) >= 1.0;
        // Only a whole disc of the marker's size tells a manoeuvre: a partly hidden or merged
        // one has a biased centre (occluder edges, a neighbour).
        const double expected_r = std::max(t.filter.circle().r, 1.0);
        // A disc cut by the frame edge is fitted on the arc inside the frame only: its centre
        // is known only as well as the radius along the arc's axis, and the codec's edge
        // blocks and the blur of a marker leaving at speed bend that arc (on the exits preset
        // such fits were 2 px off at 95 % in view, and the velocity they set carried the
        // prediction 3-4 px off while the marker left). Its sigma grows with the missing rim,
        // to a radius for half a rim, and it shows no manoeuvre.
        const double rim_inside = RimInsideShare(d.circle);
        const bool near_other = NearOtherMarker(t, d.circle);
        const bool shows_manoeuvre =
            d.refined && rim_inside >= 1.0 &&
            std::abs(d.circle.r - expected_r) / expected_r <= kWholeDiscRadiusChange;
        CircleMeasurement m = MeasurementOf(d, t.filter.circle().r);
        if (rim_inside >= 1.0 && !near_other) MeasureLookBlur(&t, d);
        if (rim_inside < 1.0) {
          const double cut_sigma_px = 2.0 * (1.0 - rim_inside) * d.circle.r;
          m.position_sigma_px = std::max(m.position_sigma_px, cut_sigma_px);
          m.radius_sigma_px = std::max(m.radius_sigma_px, cut_sigma_px);
        }
        const bool dim = IsDim(t, d.circle);
        const bool fast = IsFast(t, time_s - last_time_s);
        CircleMeasurement anchored;
        // Only a disc inside the frame whose look is the anchor's whole look (a partly hidden
        // marker is dim too; kMinAnchorCorrelation refuses its match). Not asked to be of the
        // marker's size (IsWholeDisc, shows_manoeuvre): a dim fit shrinks onto the lit cap by
        // 10..20 %, so that test refused the anchor exactly when the fit was most biased, and
        // the fits then drew the filter's radius down unopposed (lowlight preset, seed 7: a
        // 10.1 px marker at 8.0 px within 12 frames, its centre 2 px off).
        //
        // A marker that started dim (first_look_dim) is measured by its anchor on its bright
        // frames too, beside the fit (kept at its own sigma) and the first look below. Both
        // looks are of the dim start, but the first look is matched by Gauss-Newton over
        // centre and scale from the prediction, and on a bright frame that match can slide to
        // another scale: brightness seed 3 re-encoded (crf 23), marker 2 (r 11.4 px), frames
        // 116..138, its scale fell 13..18 % in two frames and its centre 1.0..1.6 px towards
        // the light, fused at 0.4 px (P@1 of the marker 0.88 -> 1.000 with the anchor), while the
        // anchor, the start's square matched over shifts, was 0.1..0.6 px off at correlation
        // 0.985 (frames 116..132). On the bright frames where the first look was fused
        // (brightness seeds 3, 303 and 3 re-encoded), the first look was > 1 px off on 46
        // frames, the anchor on 13.
        const bool bright_after_dim_start = !dim && t.first_look_dim && !near_other;
        if (!fast && d.refined && rim_inside >= 1.0 && (dim || bright_after_dim_start) &&
            DimAnchorMeasurement(t, &anchored)) {
          t.filter.Update(anchored, false);
          if (dim) {
            m.position_sigma_px = std::max(m.position_sigma_px, kDimFitSigmaRadii * d.circle.r);
            m.radius_sigma_px = std::max(m.radius_sigma_px, kDimFitSigmaRadii * d.circle.r);
          }
        }
        // A smeared whole disc: its anchor's look, matched around the fit (the prediction of a
        // fast marker is the noisier guess), measures the position (kMaxAnchorTravelRadii).
        // An unrefined fit (a Hough proposal whose smeared rim the refiner did not take) does
        // too: it only places the search, which reaches 3 sigma + a margin around it, and the
        // match must still correlate and pass the gate. Without it, a shaded ball smeared over
        // a mid-gray background (exits, seed 11: r 9 px at 0.7..0.9 radii a frame, every fit
        // unrefined) was placed by proposals on the lit cap, 1.3 px towards the light and
        // 1.2 px small for 50 frames, and the frame-to-frame look chained on from there.
        if (fast && whole_disc && rim_inside >= 1.0)
          UpdateBySmearedAnchor(&t, d.circle, time_s - last_time_s);
        // A fit smaller than the marker and off its prediction is a part of its disc (the lit
        // cap of a ball whose shaded limb sinks into a background as dark, or a disc smeared
        // by a motion the filter does not know yet): its centre lies towards the visible part
        // by up to the radius it lacks. A strong match of the marker's whole last look is not
        // pulled so, and takes the position; the partial fit keeps a say as loose as its
        // possible offset. (On exits, seed 11, a marker starting at 0.9 radii a frame was fitted
        // at frame 1 as a 7.6 px cap of its 9.1 px disc, 2.7 px behind; its look matched at
        // 0.94, 0.3 px off. Trusted at its 0.5 px residual, the fit set the velocity and the
        // look chain 2..3.5 px behind for 30 frames.)
        // A fit of the marker's size that lands where that strong match says the marker is
        // not (farther than kFitLookDisagreementSigmas of the two together) is no better: the
        // same seed off the prediction, settled on a part of the rim and the clutter beside it
        // (exits, seed 3: a new marker at 0.7 radii a frame, fitted at frame 1 as a 9.2 px
        // disc of its 10.3 px, 0.89 of it and so whole, 2.9 px from its look matched at 0.97,
        // 0.6 px off; trusted at its 0.4 px residual, the fits stayed 3..9 px behind for 11
        // frames). Its say is then as loose as the disagreement.
        const double fit_look_distance_px = t.look_match ? Distance(d.circle, *t.look_match) : 0.0;
        const bool fit_off_look =
            t.look_match &&
            fit_look_distance_px >
                kFitLookDisagreementSigmas * std::hypot(m.position_sigma_px, kLookPositionSigmaPx);
        if ((!whole_disc || fit_off_look) && rim_inside >= 1.0 && t.look_match && !t.look_is_fine &&
            t.look_correlation >= kWholeLookCorrelation && UpdateByLook(&t, true)) {
          m.position_sigma_px =
              std::max(m.position_sigma_px, 0.5 * std::max(t.marker_r - d.circle.r, 0.0));
          if (fit_off_look)
            m.position_sigma_px = std::max(m.position_sigma_px, fit_look_distance_px);
        }
        // A sharp, bright marker's first look measures where it is and how large. Where only
        // part of its rim has edges, the partial fit keeps a say as loose as its bias
        // (kPartialArcFitSigmaRadii). Where the rim is whole, the look is a second, independent
        // measurement beside the fit, at its own sigma. Why: a whole, well-supported rim may
        // still not be the rim. Where a ball lit from above and in front sits on a surface as
        // bright as its ambient-lit limb (athlete, seed 5: gray markers on a light blue shirt),
        // the lower two thirds of the rim have no step at all, and the edges found there are the
        // shading's own fall-off, 1..2.5 px inside the rim; they lie on one smaller circle (fits
        // from the true circle: rms 0.26 px, 85 % support, r -0.6 px, 0.6 px towards the light
        // on three of six markers), so neither the support nor the residual shows it. The look,
        // matched by normalised correlation, does not depend on where the edges are. Fused at
        // the fit's own sigma (not loosened as for a partial arc), the fit's bias is halved
        // where it has one and the two agree where it has none.
        CircleMeasurement first_look;
        if (!fast && !dim && d.refined && rim_inside >= 1.0 && !near_other &&
            FirstLookMeasurement(t, t.filter.circle(), &first_look)) {
          t.filter.Update(first_look, false);
          if (d.edge_support < kWellSupportedEdgeShare) {
            // The ceiling applies only once the marker has grown past its first size: a marker
            // at its first size keeps 0.15 r (a fit on its shrinking arc as it goes behind an
            // occluder errs with the radius; at 1.5 px instead of 1.65 a coasting 11 px marker's
            // biased arcs outweighed its prediction, EngineTest.CoastingMarkerIsNotTakenBack...).
            const double partial_arc_sigma_px = std::min(
                kPartialArcFitSigmaRadii * d.circle.r,
                std::max(kMaxPartialArcFitSigmaPx, kPartialArcFitSigmaRadii * t.first_look_r));
            m.position_sigma_px = std::max(m.position_sigma_px, partial_arc_sigma_px);
            m.radius_sigma_px = std::max(m.radius_sigma_px, partial_arc_sigma_px);
          }
        }
        if (t.look_match && t.look_is_fine) {
          // The look's shift from the last frame is the finer position (a streak matches a
          // streak); the fit of a smeared rim is unbiased but coarse, and anchors the chain
          // of shifts, which would otherwise drift.
          UpdateByLook(&t, false);
          m.position_sigma_px = std::max(m.position_sigma_px, kBlurredFitSigmaRadii * d.circle.r);
        }
        t.filter.Update(m, shows_manoeuvre);
        if (whole_disc) {
          // A ball's image grows or shrinks only as fast as its distance changes
          // (d ln r / dt = -v_z / Z): a faster change is the detector drifting onto a
          // highlight or a shading edge, which the filter may follow but the marker's size
          // must not.
          const double max_step =
              options.max_radius_log_rate_per_s * std::max(time_s - t.last_measured_time_s, 0.0);
          t.marker_r = std::clamp(t.filter.circle().r, t.marker_r * std::exp(-max_step),
                                  t.marker_r * std::exp(max_step));
        }
        const double mean = RelativeDiscMean(d.circle);
        if (mean >= 0) t.appearance = t.appearance < 0 ? mean : 0.9 * t.appearance + 0.1 * mean;
        t.status = MarkerStatus::kMeasured;
        t.quality = d.score;
        t.last_measured = d.circle;
        t.last_measured_time_s = time_s;
        UpdateTurnRate(&t, time_s, !near_other);
        StoreLook(&t);
        if (d.refined && whole_disc && rim_inside >= 1.0 && !dim && !near_other)
          RetakeSharedAnchor(&t, d.circle);
        // A bright, whole, well-supported fit of a sharp disc is where the marker is.
        if (!fast && whole_disc && !dim && d.edge_support >= kWellSupportedEdgeShare) {
          StoreAnchor(&t, t.filter.circle());
          t.whole_fits[t.whole_fit_count % kCoastVelocityFits] =
              Eigen::Vector3d(time_s, d.circle.cx, d.circle.cy);
          ++t.whole_fit_count;
          if (d.refined && rim_inside >= 1.0 && !near_other) CalibrateFirstLook(&t, d.circle);
        }
      } else if (!t.take_back_ambiguous && t.look_match && MeasureByLook(&t, time_s)) {
        // Measured by the look alone: position only, coarse.
      } else if (options.use_tracker && t.status == MarkerStatus::kPredicted &&
                 !t.take_back_ambiguous && !t.look_match && FindCoastingLook(&t) &&
                 MeasureByLook(&t, time_s)) {
        // A coasting marker whose rim no fit holds but whose whole look is there.
      } else if (MeasureByDimAnchor(&t, time_s)) {
        // A dim marker whose rim no fit holds but whose anchor's whole look is there.
      } else if (time_s - t.last_measured_time_s <= options.max_coast_s &&
                 InsideFraction(t.filter.circle()) > 0.0) {
        // A coast starts on the velocity of the marker's last whole fits, if they are recent
        // (kCoastVelocitySpanS), not on the one its partial fits left.
        Eigen::Vector2d coast_velocity_px_s;
        if (t.status == MarkerStatus::kMeasured && CoastVelocity(t, time_s, &coast_velocity_px_s))
          t.filter.SetVelocity(coast_velocity_px_s);
        t.status = MarkerStatus::kPredicted;
      } else {
        MarkLost(&t, time_s);
      }
    }
    for (Track& t : tracks)
      t.was_fast = t.status != MarkerStatus::kLost && IsFast(t, time_s - last_time_s);
    if (any_lost) Reacquire(time_s);
  }

  // A marker that left the frame comes back across the border, within the largest reach of
  // where it went out, and can be measured as soon as half its disc is in view. So the strips
  // along the border within that reach, as deep as it can have come in since the last frame
  // (EntryMarginPx) plus its radius, are searched on every frame: a few hundred pixels by a
  // few radii, a fraction of a full-frame search. (Searched every full_frame_search_interval
  // frames instead, on the exits preset the markers came back 2..3 frames after they were
  // half in view, unmeasured meanwhile, and were first fitted as a disc well inside the frame.)
  void SearchFrameBorders(const cv::Mat& frame, double time_s) {
    const cv::Rect whole(0, 0, frame_size.width, frame_size.height);
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      Track& t = tracks[i];
      if (t.status != MarkerStatus::kLost || !t.left_frame) continue;
      const cv::Rect reach_window = SearchWindow(t.lost_anchor.cx, t.lost_anchor.cy,
                                                 options.max_reacquire_distance_px, frame_size);
      const int depth =
          std::min(std::min(frame_size.width, frame_size.height),
                   static_cast<int>(std::ceil(EntryMarginPx(t, time_s) + t.lost_anchor.r)) + 1);
      const cv::Rect strips[] = {cv::Rect(0, 0, depth, frame_size.height),
                                 cv::Rect(frame_size.width - depth, 0, depth, frame_size.height),
                                 cv::Rect(0, 0, frame_size.width, depth),
                                 cv::Rect(0, frame_size.height - depth, frame_size.width, depth)};
      for (const cv::Rect& strip : strips) {
        const cv::Rect window = strip & reach_window & whole;
        if (window.area() == 0) continue;
        t.search = window;
        DetectIn(SearchDetector(&full_frame_detector, window, t.lost_anchor.r), frame, window,
                 t.lost_anchor, std::max(ReachPx(t, time_s), 1.0), static_cast<int>(i));
      }
    }
  }

  // The least-squares slope (px/s) of the centres of the marker's recent whole fits (see
  // kCoastVelocityFits); false when they are too few, too old or not on a line
  // (kMaxCoastVelocityResidualPx).
  static bool CoastVelocity(const Track& t, double time_s, Eigen::Vector2d* velocity_px_s) {
    const int stored = std::min(t.whole_fit_count, kCoastVelocityFits);
    if (stored < kMinCoastVelocityFits) return false;
    const Eigen::Vector3d& newest = t.whole_fits[(t.whole_fit_count - 1) % kCoastVelocityFits];
    if (time_s - newest.x() > kCoastVelocitySpanS) return false;
    // Sums over the fits of dt (from the newest, for conditioning), dt^2, and the centre and
    // dt times the centre.
    int n = 0;
    double sum_t = 0.0, sum_tt = 0.0;
    Eigen::Vector2d sum_c = Eigen::Vector2d::Zero(), sum_tc = Eigen::Vector2d::Zero();
    for (int k = 0; k < stored; ++k) {
      const Eigen::Vector3d& fit = t.whole_fits[k];
      const double dt = fit.x() - newest.x();
      if (-dt > kCoastVelocitySpanS) continue;
      ++n;
      sum_t += dt;
      sum_tt += dt * dt;
      sum_c += fit.tail<2>();
      sum_tc += dt * fit.tail<2>();
    }
    const double denominator = n * sum_tt - sum_t * sum_t;
    if (n < kMinCoastVelocityFits || !(denominator > 0)) return false;
    const Eigen::Vector2d velocity = (n * sum_tc - sum_t * sum_c) / denominator;
    const Eigen::Vector2d mean_c = sum_c / n;
    const double mean_t = sum_t / n;
    double sum_residual_sq = 0.0;
    for (int k = 0; k < stored; ++k) {
      const Eigen::Vector3d& fit = t.whole_fits[k];
      const double dt = fit.x() - newest.x();
      if (-dt > kCoastVelocitySpanS) continue;
      sum_residual_sq += (fit.tail<2>() - mean_c - (dt - mean_t) * velocity).squaredNorm();
    }
    if (std::sqrt(sum_residual_sq / n) > kMaxCoastVelocityResidualPx) return false;
    *velocity_px_s = velocity;
    return true;
  }

  // A coasting marker whose assigned candidate another coasting marker explains about as well
  // (the assignment with the two swapped costs less than kAmbiguousTakeBackCost more) is not
  // taken back on this frame: which of two hidden markers came out, their predictions cannot
  // tell, and a wrong guess is an identity switch that no later frame undoes, with "measured"
  // rows on nothing while the other marker is still hidden. Both coast on; the marker is taken
  // back once its prediction tells it from the other's. Measured (occlusion, seed 202, frame
  // 221): markers 4 and 5 hidden for 25 and 18 frames (position sigmas 43 and 27 px), marker
  // 4 coming out 29 px from its prediction and 24 px from marker 5's; both gates held it, the
  // costs differed by 0.11, and marker 5 took it (an identity switch, then 13 frames measured
  // on marker 4's disc while marker 5 was hidden: 11 % ghosts).
  void LeaveAmbiguousTakeBacksOut(int rows, int cols) {
    for (Track& t : tracks) t.take_back_ambiguous = false;
    const auto cost_of = [&](int r, int c) {
      return cost[static_cast<std::size_t>(r) * static_cast<std::size_t>(cols) +
                  static_cast<std::size_t>(c)];
    };
    for (int r = 0; r < rows; ++r) {
      const int c = assignment[r];
      if (c < 0 || tracks[r].status != MarkerStatus::kPredicted) continue;
      for (int o = 0; o < rows; ++o) {
        if (o == r || tracks[o].status != MarkerStatus::kPredicted) continue;
        const double other_takes_c = cost_of(o, c);
        if (other_takes_c >= kForbiddenCost) continue;
        // In the swap, the other's own candidate (if it has one) goes to `r`.
        const int other_c = assignment[o];
        const double r_takes_other_c = other_c >= 0 ? cost_of(r, other_c) : 0.0;
        if (r_takes_other_c >= kForbiddenCost) continue;
        const double chosen = cost_of(r, c) + (other_c >= 0 ? cost_of(o, other_c) : 0.0);
        const double swapped = other_takes_c + r_takes_other_c;
        if (swapped - chosen < kAmbiguousTakeBackCost) tracks[r].take_back_ambiguous = true;
      }
    }
    for (int r = 0; r < rows; ++r) {
      if (tracks[r].take_back_ambiguous) assignment[r] = -1;
    }
  }

  // What marker `r` is about to be measured with this frame: its assigned candidate, or
  // else its look match. False when it has neither (it will coast).
  bool ProposedMeasurement(int r, CircleMeasurement* m) const {
    const Track& t = tracks[r];
    if (t.status == MarkerStatus::kLost) return false;
    if (assignment[r] >= 0) {
      *m = MeasurementOf(candidates[assignment[r]].detection, t.filter.circle().r);
      return true;
    }
    if (!t.look_match) return false;
    m->circle = *t.look_match;
    m->circle.r = t.filter.circle().r;
    m->position_sigma_px = kLookPositionSigmaPx;
    m->radius_sigma_px = kLookRadiusSigmaPx;
    return true;
  }

  // Two balls overlap in view only when one passes in front of the other. Then what the
  // detector and the look match see there is the front ball's rim and look, plus the part of
  // the hidden one that still shows: the front ball's measurement is that of a whole disc,
  // the hidden one's is biased towards the front one (a partial disc, a look that matches the
  // front ball, which looks the same), and following it bends the hidden marker's velocity
  // onto the other's path (on crossing fast markers, a hidden marker "measured" on the front
  // one left on its orbit). So when the measurements proposed for two markers would put their
  // discs over each other, the one the proposal explains worse (the larger Mahalanobis
  // distance to its own prediction) is left to coast on its prediction this frame; the
  // other keeps its measurement.
  void ResolveOverlappingMeasurements(int rows) {
    // A look found where another marker is expected is that marker's look (markers of a set
    // look alike), as a disc there is that marker (ExpectedOtherMarker).
    for (int r = 0; r < rows; ++r) {
      Track& t = tracks[r];
      if (t.look_match && ExpectedOtherMarker(t, *t.look_match)) {
        t.look_match.reset();
        t.look_visibility = 0.0;
      }
    }
    for (int a = 0; a < rows; ++a) {
      CircleMeasurement ma;
      if (!ProposedMeasurement(a, &ma)) continue;
      for (int b = a + 1; b < rows; ++b) {
        CircleMeasurement mb;
        if (!ProposedMeasurement(b, &mb)) continue;
        const double overlap_px = kHidingOverlap * (tracks[a].marker_r + tracks[b].marker_r);
        // The predictions tell it too: a partly hidden disc's fit is pushed away from the
        // disc in front (only its far side shows), so its proposal may sit clear of it.
        // (Not when the proposals show two separate discs: a coasting marker's prediction may
        // be off by more than the overlap.)
        double apart_px = Distance(ma.circle, mb.circle);
        if (apart_px < tracks[a].marker_r + tracks[b].marker_r)
          apart_px =
              std::min(apart_px, Distance(tracks[a].filter.circle(), tracks[b].filter.circle()));
        if (apart_px >= overlap_px) continue;
        // The hidden one's look no longer matches as well as the front one's, which shows
        // whole (on the fast preset 0.75..0.8 against 0.94..0.97 over the crossings); without
        // looks to compare, the proposal explained worse by its own prediction is the hidden one.
        const double va = tracks[a].look_visibility, vb = tracks[b].look_visibility;
        int hidden;
        if (va >= 0 && vb >= 0 && va != vb) {
          hidden = va < vb ? a : b;
        } else {
          hidden = tracks[a].filter.MahalanobisSquared(ma) > tracks[b].filter.MahalanobisSquared(mb)
                       ? a
                       : b;
        }
        assignment[hidden] = -1;
        tracks[hidden].look_match.reset();
        if (hidden == a) break;
      }
    }
  }

  // Whether candidate `c` for marker `t`, which left the frame, shows what was already in view
  // where it lies on the frame the marker was lost on (scene_while_out), when the marker was
  // out of view: then it is scenery, not the marker coming back. Pixels, not places: a still
  // thing's fits may wander by more than a marker moves between frames (exits, seed 42: a still
  // ball crossed by a bar fits as two circles 6 px apart, alternately; re-encoded with libx264
  // crf 23 only one of them was seen on the frames after the loss, the other was taken for the
  // marker on its first frame and held for 190 frames, 30 % ghosts; seed 17: fits of a still
  // disc 13 px apart), and a place remembered from a marker's own first whole disc refused it
  // for as long as it stayed there. The disc's pixels in view (of the marker's whole size) are
  // compared, so a disc cut by the border is judged too.
  bool InViewWhileOut(const Track& t, const Circle& c) const {
    if (!t.left_frame || t.scene_while_out.size() != gray.size()) return false;
    const double r = t.marker_r;
    EnsureGrayAround(c.cx, c.cy, r + 2.0);
    const int x0 = std::max(0, static_cast<int>(std::floor(c.cx - r)));
    const int x1 = std::min(gray.cols - 1, static_cast<int>(std::ceil(c.cx + r)));
    const int y0 = std::max(0, static_cast<int>(std::floor(c.cy - r)));
    const int y1 = std::min(gray.rows - 1, static_cast<int>(std::ceil(c.cy + r)));
    internal::NccSums sums;
    for (int y = y0; y <= y1; ++y) {
      const unsigned char* now = gray.ptr<unsigned char>(y);
      const unsigned char* then = t.scene_while_out.ptr<unsigned char>(y);
      for (int x = x0; x <= x1; ++x) {
        const double dx = x - c.cx, dy = y - c.cy;
        if (dx * dx + dy * dy <= r * r) sums.Add(now[x], then[x]);
      }
    }
    return sums.n >= kMinSceneryPixels && sums.Score() >= kSceneryCorrelation;
  }

  // The cost of lost marker `t` taking candidate `d` back (kForbiddenCost where it may not):
  // nearest to where it was lost, of its size and look. Identity across a loss rests on it.
  // (Geometric tests first: MayBeLostMarker asks it of every acquisition candidate, and the
  // look tests sample the frame.)
  double ReacquisitionCost(const Track& t, const CircleCandidate& d, double time_s) const {
    const double radius_ratio = d.circle.r / std::max(0.5, t.lost_anchor.r);
    if (std::abs(std::log(radius_ratio)) > options.max_reacquire_radius_log_ratio)
      return kForbiddenCost;
    const double reach = ReachPx(t, time_s);
    const double distance = Distance(d.circle, t.lost_anchor);
    if (distance > reach) return kForbiddenCost;
    if (t.left_frame && BorderDistancePx(d.circle) > EntryMarginPx(t, time_s))
      return kForbiddenCost;
    if (InViewWhileOut(t, d.circle)) return kForbiddenCost;
    if (!LooksLike(t, d)) return kForbiddenCost;
    if (t.left_frame && !LooksLikeFirstLook(t, d.circle)) return kForbiddenCost;
    return distance / reach + std::abs(std::log(radius_ratio)) + (1.0 - d.score);
  }

  // Lost markers take the candidates nobody else took, cheapest first (ReacquisitionCost).
  void Reacquire(double time_s) {
    lost_tracks.clear();
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      // A marker lost on this very frame waits for the next one.
      if (tracks[i].status == MarkerStatus::kLost && tracks[i].lost_since_s < time_s)
        lost_tracks.push_back(static_cast<int>(i));
    }
    const int rows = static_cast<int>(lost_tracks.size());
    const int cols = static_cast<int>(candidates.size());
    if (rows == 0 || cols == 0) return;
    internal::AssignScratch(&cost, static_cast<std::size_t>(rows) * cols, kForbiddenCost);
    for (int c = 0; c < cols; ++c) {
      const CircleCandidate& d = candidates[c].detection;
      if (taken[c] || d.score < options.min_reacquire_score || NearActiveTrack(d.circle)) continue;
      for (int r = 0; r < rows; ++r)
        cost[r * cols + c] = ReacquisitionCost(tracks[lost_tracks[r]], d, time_s);
    }
    solver.Solve(cost, rows, cols, &assignment);
    for (int r = 0; r < rows; ++r) {
      if (assignment[r] < 0) continue;
      const CircleCandidate& d = candidates[assignment[r]].detection;
      Track& t = tracks[lost_tracks[r]];
      const double rim_inside = RimInsideShare(d.circle);
      if (t.left_frame && rim_inside < 1.0) {
        // A marker coming back into the frame shows a cut disc first, whose fit is a smaller
        // circle inside what is in view (on the exits preset r -1.7..-2.7 px, the centre
        // 2..7 px inward); started from it, the marker kept the small radius for the next ten
        // frames and its fits were pulled off by it. Its size is the one it left with (the
        // gap is short), and its centre is trusted as a cut disc's (step 5). (Moving the
        // centre out by the radius the fit lacks did not help: 0.763 vs 0.768 P@1.)
        Circle start = d.circle;
        start.r = t.lost_anchor.r;
        StartTrack(&t, start, time_s, d.score,
                   std::max(0.5, 2.0 * (1.0 - rim_inside) * t.lost_anchor.r));
        continue;
      }
      StartTrack(&t, d.circle, time_s, d.score);
    }
  }
};

Engine::Engine(const Options& options) : impl_(std::make_unique<Impl>(options)) {}
Engine::~Engine() = default;

std::unique_ptr<Engine> Engine::Create(const Options& options) {
  options.Validate();
  return std::unique_ptr<Engine>(new Engine(options));
}

void Engine::Init(const cv::Mat& frame, double time_s, const std::vector<Circle>& circles,
                  const std::vector<int>& ids, std::int64_t first_frame_index) {
  Impl& m = *impl_;
  m.BeginSequence(frame, time_s, first_frame_index);
  if (!ids.empty() && ids.size() != circles.size()) {
    throw std::invalid_argument("Engine::Init: " + std::to_string(ids.size()) + " ids for " +
                                std::to_string(circles.size()) +
                                " circles; give one id per circle");
  }
  if (circles.empty()) throw std::invalid_argument("Engine::Init: no circles to track");
  if (static_cast<int>(circles.size()) > m.options.max_markers) {
    throw std::invalid_argument(
        "Engine::Init: " + std::to_string(circles.size()) +
        " circles exceed max_markers = " + std::to_string(m.options.max_markers));
  }
  for (std::size_t i = 0; i < circles.size(); ++i) {
    const Circle& c = circles[i];
    if (!CircleInside(c, m.frame_size)) {
      std::ostringstream s;
      s << "Engine::Init: circle " << i << " (x=" << c.cx << ", y=" << c.cy << ", r=" << c.r
        << ") is not inside the " << m.frame_size.width << "x" << m.frame_size.height
        << " frame; the centre must lie in the image and r must be > 0";
      throw std::invalid_argument(s.str());
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (Distance(c, circles[j]) < 0.5 * std::min(c.r, circles[j].r)) {
        std::ostringstream s;
        s << "Engine::Init: circles " << j << " and " << i
          << " overlap (centres closer than half a radius); each marker must be given once";
        throw std::invalid_argument(s.str());
      }
    }
    if (!ids.empty()) {
      for (std::size_t j = 0; j < i; ++j) {
        if (ids[j] == ids[i])
          throw std::invalid_argument("Engine::Init: id " + std::to_string(ids[i]) +
                                      " is given twice");
      }
    }
  }
  for (std::size_t i = 0; i < circles.size(); ++i) {
    m.tracks.emplace_back(ids.empty() ? static_cast<int>(i) : ids[i], m.options);
    m.StartTrack(&m.tracks.back(), circles[i], time_s, 1.0);
    // A circle given to Init is taken as the marker (its anchor is taken there too): its first
    // look is used from the start, and refused only if it comes to disagree with the marker's
    // well-supported fits (kMaxFirstLookDisagreementPx). Measuring its offset first would not
    // do: well-supported fits of a small shaded ball are not free of bias either (on the
    // approach preset, seed 11, r 7 px, they sat 0.76 px towards the light and 10 % small
    // against a look taken at the true circle; correcting the look by them took P@1 0.996 ->
    // 0.292).
    m.tracks.back().first_look_calibrated = !m.tracks.back().first_look_values.empty();
  }
  // Where two of Init's circles overlap (with their blur), the anchor each marker took holds
  // the other's pixels inside its own disc; which one is in front, the circles do not say
  // (Track::anchor_shared). Only the corners of its square do not count: there the other's
  // pixels are as any clutter beside the marker.
  for (std::size_t i = 0; i < circles.size(); ++i) {
    Impl::Track& t = m.tracks[m.tracks.size() - circles.size() + i];
    for (std::size_t j = 0; j < circles.size(); ++j) {
      if (j != i && !t.anchor_look.empty() &&
          Distance(circles[j], circles[i]) < circles[j].r + circles[i].r + kDiscBlurReachPx)
        t.anchor_shared = true;
    }
    m.Record(&t);
  }
  m.FillResult(&m.initial_result, time_s);
  m.initial_result.markers_requested = static_cast<int>(circles.size());
  m.result = m.initial_result;
  m.gray_lazy.End();
}

int Engine::Acquire(const cv::Mat& frame, double time_s, int count,
                    std::int64_t first_frame_index) {
  Impl& m = *impl_;
  if (count < 1 || count > m.options.max_markers) {
    throw std::invalid_argument(
        "Engine::Acquire: count = " + std::to_string(count) +
        " must be in 1..max_markers = " + std::to_string(m.options.max_markers));
  }
  m.BeginSequence(frame, time_s, first_frame_index);
  m.acquisition_target = count;
  int found = 0;
  for (bool by_shape_alone : {false, true}) {
    m.candidates.clear();
    const bool colour_scored = m.TiledCandidates(frame, by_shape_alone);
    m.RankForAcquisition(count - found);
    for (const Impl::Candidate& c : m.candidates) {
      if (found == count) break;
      if (c.detection.score < m.options.min_reacquire_score) continue;
      if (by_shape_alone && !m.ShowsWholeBallRim(c)) continue;
      if (m.NearActiveTrack(c.detection.circle)) continue;
      m.tracks.emplace_back(found, m.options);
      m.StartTrack(&m.tracks.back(), c.detection.circle, time_s, c.detection.score);
      m.Record(&m.tracks.back());
      ++found;
    }
    if (!m.AcquireByShapeToo(colour_scored)) break;
  }
  m.last_acquisition_s = time_s;
  m.FillResult(&m.initial_result, time_s);
  m.initial_result.markers_requested = count;
  m.result = m.initial_result;
  m.gray_lazy.End();
  return found;
}

const FrameResult& Engine::Process(const cv::Mat& frame, double time_s, std::int64_t frame_index) {
  Impl& m = *impl_;
  m.frame_index = frame_index >= 0 ? frame_index : m.frame_index + 1;
  m.result.error.clear();
  m.result.markers_requested = m.initial_result.markers_requested;
  std::string problem;
  if (m.frame_type < 0) {
    problem = "Engine::Process called before Init or Acquire";
  } else if (frame.size() != m.frame_size || frame.type() != m.frame_type) {
    problem = DescribeFrameProblem(frame);
    if (problem.empty()) {
      std::ostringstream s;
      s << "frame " << m.frame_index << " is " << frame.cols << "x" << frame.rows << " type "
        << frame.type() << " but the sequence started with " << m.frame_size.width << "x"
        << m.frame_size.height << " type " << m.frame_type << "; every frame must match the first";
      problem = s.str();
    }
  } else if (!(time_s > m.last_time_s) || !std::isfinite(time_s)) {
    std::ostringstream s;
    s << "frame " << m.frame_index << " has timestamp " << time_s
      << " s, not after the previous one (" << m.last_time_s << " s)";
    problem = s.str();
  }
  if (!problem.empty()) {
    m.result.error = problem;
    m.result.frame_index = m.frame_index;
    m.result.time_s = time_s;
    m.result.markers_found = 0;
    for (MarkerState& s : m.result.markers) {
      s.status = MarkerStatus::kLost;
      s.circle = Circle{};
      s.quality = 0.0;
    }
    return m.result;
  }
  m.Step(frame, time_s);
  m.AcquireNewMarkers(frame, time_s);
  m.EnsureTrackerSeeds();
  m.gray_lazy.End();
  m.last_time_s = time_s;
  for (Impl::Track& t : m.tracks) m.Record(&t);
  m.FillResult(&m.result, time_s);
  return m.result;
}

const FrameResult& Engine::InitialResult() const { return impl_->initial_result; }

int Engine::MarkerCount() const { return static_cast<int>(impl_->tracks.size()); }

std::vector<TrajectoryRow> Engine::SmoothedTrajectory() const {
  const Impl& m = *impl_;
  if (!m.options.record_for_smoothing) {
    throw std::logic_error("Engine::SmoothedTrajectory needs Options::record_for_smoothing");
  }
  std::vector<TrajectoryRow> rows;
  if (m.tracks.empty()) return rows;
  const std::size_t frames = m.tracks.front().recorded_frames.size();
  rows.reserve(frames * m.tracks.size());
  std::vector<std::vector<KalmanFilter::State>> smoothed(m.tracks.size());
  for (std::size_t i = 0; i < m.tracks.size(); ++i) smoothed[i] = m.tracks[i].smoother.Smooth();
  for (std::size_t f = 0; f < frames; ++f) {
    for (std::size_t i = 0; i < m.tracks.size(); ++i) {
      const Impl::Track& t = m.tracks[i];
      TrajectoryRow row;
      row.frame = t.recorded_frames[f];
      row.id = t.id;
      row.status = t.recorded_status[f];
      row.quality = t.recorded_quality[f];
      if (row.status != MarkerStatus::kLost) {
        const KalmanFilter::State& x = smoothed[i][t.recorded_step[f]];
        row.circle = Circle{x(0), x(1), x(4)};
      }
      rows.push_back(row);
    }
  }
  return rows;
}

}  // namespace sphere
