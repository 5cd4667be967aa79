// Plots of the tracking field (OTB, Wu et al. 2013) and a generic line plot, drawn with OpenCV
// so that no plotting dependency is needed: precision (share of frames within a centre-error
// threshold, 0..50 px) and success (share of frames whose box IoU exceeds a threshold, 0..1).
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/metrics.hpp"

namespace sphere {

// One named curve. x and y have the same length; a non-finite y breaks the line.
struct PlotSeries {
  std::string name;
  std::vector<double> x, y;
};

// A white-background line plot: title, axis labels, ticks at round values, grid, one colour per
// series and a legend placed in the emptiest corner. Axis ranges cover the data (y from 0 when
// all values are >= 0). Returns an 8-bit BGR image of `size` (at least 240 x 180).
cv::Mat DrawLinePlot(const std::string& title, const std::string& x_label,
                     const std::string& y_label, const std::vector<PlotSeries>& series,
                     cv::Size size = {800, 560});

// OTB precision plot of each run (its precision_curve), legend "name  P@1 .. P@2 .. P@5 ..",
// sorted best first by precision at 2 px.
cv::Mat DrawPrecisionPlot(const std::vector<SequenceMetrics>& runs, cv::Size size = {800, 560});
// OTB success plot of each run (its success_curve), legend "name  AUC ..", sorted by AUC.
cv::Mat DrawSuccessPlot(const std::vector<SequenceMetrics>& runs, cv::Size size = {800, 560});

// Writes `image` as PNG; throws std::runtime_error naming the path on failure.
void WritePng(const std::string& path, const cv::Mat& image);

}  // namespace sphere
