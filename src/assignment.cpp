#include "sphere/assignment.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "sphere/internal/scratch_mat.hpp"

namespace sphere {

void AssignmentSolver::Reserve(int max_rows, int max_cols) {
  const auto n = static_cast<std::size_t>(std::max({max_rows, max_cols, 0}));
  internal::ReserveScratch(&padded_, n * n);
  for (std::vector<double>* v : {&u_, &v_, &min_to_}) internal::ReserveScratch(v, n + 1);
  internal::ReserveScratch(&match_col_, n + 1);
  internal::ReserveScratch(&way_, n + 1);
  internal::ReserveScratch(&used_, n + 1);
}

int AssignmentSolver::Solve(const std::vector<double>& cost, int rows, int cols,
                            std::vector<int>* row_to_col) {
  assert(rows >= 0 && cols >= 0);
  assert(cost.size() >= static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols));
  internal::AssignScratch(row_to_col, static_cast<std::size_t>(rows), -1);
  if (rows == 0 || cols == 0) return 0;

  // Forbidden pairs become a cost larger than any sum of allowed ones, so the solver first
  // maximises the number of allowed pairs, then minimises their cost; the padding rows and
  // columns of the square problem cost zero.
  double max_allowed = 0.0;
  for (int i = 0; i < rows * cols; ++i) {
    if (std::isfinite(cost[i])) max_allowed = std::max(max_allowed, std::abs(cost[i]));
  }
  const int n = std::max(rows, cols);
  const double forbidden = (max_allowed + 1.0) * (n + 1);
  internal::AssignScratch(&padded_, static_cast<std::size_t>(n) * n, 0.0);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      const double x = cost[r * cols + c];
      padded_[r * n + c] = std::isfinite(x) ? x : forbidden;
    }
  }

  // Shortest augmenting path with row/column potentials (1-based, index 0 is a sentinel).
  const double kInf = std::numeric_limits<double>::infinity();
  internal::AssignScratch(&u_, static_cast<std::size_t>(n + 1), 0.0);
  internal::AssignScratch(&v_, static_cast<std::size_t>(n + 1), 0.0);
  internal::AssignScratch(&match_col_, static_cast<std::size_t>(n + 1),
                          0);  // match_col_[col] = row assigned to col (1-based), 0 = none
  internal::AssignScratch(&way_, static_cast<std::size_t>(n + 1), 0);
  for (int row = 1; row <= n; ++row) {
    match_col_[0] = row;
    int col0 = 0;
    internal::AssignScratch(&min_to_, static_cast<std::size_t>(n + 1), kInf);
    internal::AssignScratch(&used_, static_cast<std::size_t>(n + 1), 0);
    do {
      used_[col0] = 1;
      const int row0 = match_col_[col0];
      double delta = kInf;
      int col1 = 0;
      for (int col = 1; col <= n; ++col) {
        if (used_[col]) continue;
        const double reduced = padded_[(row0 - 1) * n + (col - 1)] - u_[row0] - v_[col];
        if (reduced < min_to_[col]) {
          min_to_[col] = reduced;
          way_[col] = col0;
        }
        if (min_to_[col] < delta) {
          delta = min_to_[col];
          col1 = col;
        }
      }
      for (int col = 0; col <= n; ++col) {
        if (used_[col]) {
          u_[match_col_[col]] += delta;
          v_[col] -= delta;
        } else {
          min_to_[col] -= delta;
        }
      }
      col0 = col1;
    } while (match_col_[col0] != 0);
    do {
      const int col1 = way_[col0];
      match_col_[col0] = match_col_[col1];
      col0 = col1;
    } while (col0 != 0);
  }

  int assigned = 0;
  for (int col = 1; col <= n; ++col) {
    const int row = match_col_[col] - 1;
    const int c = col - 1;
    if (row < rows && c < cols && std::isfinite(cost[row * cols + c])) {
      (*row_to_col)[row] = c;
      ++assigned;
    }
  }
  return assigned;
}

}  // namespace sphere
