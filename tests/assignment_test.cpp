#include "sphere/assignment.hpp"

#include <algorithm>
#include <numeric>
#include <random>

#include <gtest/gtest.h>

namespace sphere {
namespace {

double TotalCost(const std::vector<double>& cost, int cols, const std::vector<int>& row_to_col) {
  double total = 0.0;
  for (std::size_t r = 0; r < row_to_col.size(); ++r) {
    if (row_to_col[r] >= 0) total += cost[r * cols + row_to_col[r]];
  }
  return total;
}

TEST(AssignmentSolverTest, SolvesAHandComputedSquareCase) {
  // Greedy would take (0,0)=1 and then pay 10; the optimum is 2 + 3 = 5.
  const std::vector<double> cost = {1, 2,  //
                                    3, 10};
  AssignmentSolver solver;
  std::vector<int> row_to_col;
  ASSERT_EQ(solver.Solve(cost, 2, 2, &row_to_col), 2);
  EXPECT_EQ(row_to_col, (std::vector<int>{1, 0}));
}

TEST(AssignmentSolverTest, MatchesBruteForceOnRandomRectangularProblems) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uniform(0.0, 10.0);
  AssignmentSolver solver;
  for (int trial = 0; trial < 200; ++trial) {
    const int rows = 1 + trial % 5;
    const int cols = 1 + (trial / 5) % 5;
    std::vector<double> cost(rows * cols);
    for (double& c : cost) c = uniform(rng);
    std::vector<int> row_to_col;
    const int assigned = solver.Solve(cost, rows, cols, &row_to_col);
    ASSERT_EQ(assigned, std::min(rows, cols));
    // Brute force over column permutations.
    std::vector<int> perm(std::max(rows, cols));
    std::iota(perm.begin(), perm.end(), 0);
    double best = 1e300;
    do {
      double total = 0.0;
      for (int r = 0; r < rows; ++r) {
        if (perm[r] < cols) total += cost[r * cols + perm[r]];
      }
      best = std::min(best, total);
    } while (std::next_permutation(perm.begin(), perm.end()));
    EXPECT_NEAR(TotalCost(cost, cols, row_to_col), best, 1e-9) << rows << "x" << cols;
  }
}

TEST(AssignmentSolverTest, NeverAssignsAForbiddenPairAndMaximisesAllowedPairs) {
  // Row 0 may only take column 1; row 1 prefers column 1 but can take column 0.
  const std::vector<double> cost = {kForbiddenCost, 5.0,  //
                                    4.0, 0.0};
  AssignmentSolver solver;
  std::vector<int> row_to_col;
  ASSERT_EQ(solver.Solve(cost, 2, 2, &row_to_col), 2);
  EXPECT_EQ(row_to_col, (std::vector<int>{1, 0}));

  const std::vector<double> all_forbidden = {kForbiddenCost, kForbiddenCost};
  ASSERT_EQ(solver.Solve(all_forbidden, 1, 2, &row_to_col), 0);
  EXPECT_EQ(row_to_col, (std::vector<int>{-1}));
}

}  // namespace
}  // namespace sphere
