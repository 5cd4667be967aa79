// Learning the HSV signature of the markers from labelled discs (issue 8, part 1).
//
// Marker pixels (inside inner_radius_ratio * r of each annotated disc) are told apart from their
// surroundings (an annulus annulus_inner_ratio..annulus_outer_ratio * r, plus random background
// away from every marker) by a smooth soft box: each bound is a logistic edge, hue is measured
// as a circular distance to a centre (so reds wrapping around 0 are one box), and a gray marker
// keeps the full hue range and is signed by low saturation. Ceres minimises the class-balanced
// cross-entropy of the soft box over the sampled pixels with automatic differentiation; the
// result is then hardened to the integer bounds of HsvSignature.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/hsv_detector.hpp"
#include "sphere/types.hpp"

namespace sphere {

struct HsvSignatureFitOptions {
  double inner_radius_ratio = 0.8;       // share of r sampled as marker pixels, (0, 1]
  double annulus_inner_ratio = 1.3;      // surroundings start at this many radii, >= 1
  double annulus_outer_ratio = 2.5;      // and end here, > annulus_inner_ratio
  int max_marker_samples = 4000;         // marker pixels kept (random subset), 10..1000000
  int max_background_samples = 8000;     // annulus + background pixels kept, 10..1000000
  double random_background_share = 0.5;  // share of background samples drawn anywhere, 0..1
  double edge_softness_dn = 4.0;  // DN (S, V) and hue units, > 0: width of each logistic edge
  int max_iterations = 50;        // Ceres iterations, 1..1000
  std::uint64_t seed = 1;         // pixel sampling
  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

struct HsvSignatureFit {
  HsvSignature signature;      // hardened result
  bool gray_marker = false;    // true when hue was left out (unsaturated marker or gray frames)
  double initial_cost = 0.0;   // mean cross-entropy of the soft box at the start (nats/pixel)
  double final_cost = 0.0;     // and at the end
  int iterations = 0;          // Ceres iterations
  int marker_samples = 0;      // pixels used
  int background_samples = 0;  // pixels used
  // Balanced error rate (mean of miss rate and false-accept rate, 0..1) of hard signatures on
  // the sampled pixels: the given `reference` one and the fitted one.
  double reference_error_rate = 0.0;
  double fitted_error_rate = 0.0;
};

// Fits the signature on `frames[i]` (gray, BGR or BGRA) with the annotated `circles[i]`.
// `reference` is the starting/compared signature (e.g. the current config's). Throws
// std::invalid_argument when sizes differ, a frame is unusable, no marker pixel is inside the
// frames or the options are invalid.
HsvSignatureFit FitHsvSignature(const std::vector<cv::Mat>& frames,
                                const std::vector<std::vector<Circle>>& circles,
                                const HsvSignature& reference,
                                const HsvSignatureFitOptions& options = {});

}  // namespace sphere
