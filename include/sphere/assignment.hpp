// Minimum-cost one-to-one assignment (Hungarian / Kuhn-Munkres with potentials).
// Used by the engine to assign detections to markers on a Mahalanobis cost, and by the
// evaluation to match outputs to ground truth. Sizes here are small (a few to a few tens).
#pragma once

#include <limits>
#include <vector>

namespace sphere {

// Cost of a pair that must never be assigned (outside the gate).
inline constexpr double kForbiddenCost = std::numeric_limits<double>::infinity();

// Solves the rectangular assignment problem. Keeps its scratch between calls, so repeated
// solves of the same or smaller size do not allocate.
class AssignmentSolver {
 public:
  // `cost` is row-major, rows x cols. Forbidden pairs have kForbiddenCost (or any non-finite
  // value). Fills row_to_col (size rows) with the assigned column or -1, minimising the total
  // cost over the largest possible set of allowed pairs. Returns the number of assigned rows.
  int Solve(const std::vector<double>& cost, int rows, int cols, std::vector<int>* row_to_col);

  // Sizes the scratch for problems up to max_rows x max_cols, so that no later Solve within
  // them allocates (the engine's candidate count varies from frame to frame).
  void Reserve(int max_rows, int max_cols);

 private:
  std::vector<double> padded_;  // square matrix, forbidden pairs replaced by a large finite cost
  std::vector<double> u_, v_, min_to_;
  std::vector<int> match_col_, way_;
  std::vector<char> used_;
};

}  // namespace sphere
