// A circle found by a detector, with the evidence the combined detector scores it by.
#pragma once

#include "sphere/types.hpp"

namespace sphere {

struct CircleCandidate {
  Circle circle;                 // px, image coordinates of the whole frame
  double score = 0.0;            // 0..1, combined score (MarkerDetector); higher is better
  double colour_score = 0.0;     // 0..1, share of disc pixels matching the HSV signature
  double fill_ratio = 0.0;       // 0..1, component area / circle area (HSV)
  double edge_support = 0.0;     // 0..1, share of angles with a consistent edge (refinement)
  double fit_residual_px = 0.0;  // px, RMS geometric residual of the refined fit
  double edge_sigma_px = 0.0;    // px, blur of the refined fit's rim (RefinedCircle); 0: unknown
  bool refined = false;          // true when circle comes from the sub-pixel refinement
  // HSV: > 0 when the component is a marker smeared along its motion during the exposure (a
  // capsule): the streak's length in px; circle is then its middle (the marker at
  // mid-exposure) and the streak's half-width (see HsvDetector::Options::find_smears).
  double smear_length_px = 0.0;
};

}  // namespace sphere
