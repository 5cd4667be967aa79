#include "sphere/tracking_plots.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <optional>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace sphere {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickFontScale = 0.45;
constexpr double kLabelFontScale = 0.55;
constexpr double kTitleFontScale = 0.65;
constexpr double kLegendFontScale = 0.45;
constexpr int kMinWidthPx = 240;
constexpr int kMinHeightPx = 180;
constexpr int kTargetTickCount = 8;

const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kGrid(225, 225, 225);
const cv::Scalar kAxis(60, 60, 60);

// Matplotlib's "tab10" palette (BGR), distinct for the colour-blind as far as 10 colours can be.
const cv::Scalar kPalette[] = {
    {180, 119, 31}, {14, 127, 255},  {44, 160, 44},   {40, 39, 214},  {189, 103, 148},
    {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23},
};

struct Range {
  double lo = 0.0;
  double hi = 1.0;
};

// Shares run 0..1; the headroom keeps a curve at 1 off the frame line.
constexpr Range kShareAxis{0.0, 1.04};

// Tick step of 1, 2 or 5 times a power of ten giving about `target` intervals over `span`.
double NiceStep(double span, int target) {
  const double raw = span / target;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  const double normalised = raw / magnitude;
  const double nice = normalised < 1.5   ? 1.0
                      : normalised < 3.5 ? 2.0
                      : normalised < 7.5 ? 5.0
                                         : 10.0;
  return nice * magnitude;
}

std::string TickLabel(double value, double step) {
  const int decimals = std::max(0, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.*f", decimals,
                std::abs(value) < step * 1e-6 ? 0.0 : value);
  return buffer;
}

Range DataRange(const std::vector<PlotSeries>& series, bool use_x) {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (const PlotSeries& s : series) {
    for (double v : use_x ? s.x : s.y) {
      if (!std::isfinite(v)) continue;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  if (!std::isfinite(lo)) return {0.0, 1.0};
  if (!use_x && lo >= 0.0) lo = 0.0;
  if (hi - lo < 1e-12) {
    const double pad = std::max(1.0, std::abs(hi) * 0.1);
    lo -= use_x ? pad : (lo == 0.0 ? 0.0 : pad);
    hi += pad;
  }
  return {lo, hi};
}

// Expands a data range to whole ticks.
Range RoundToTicks(Range range, double step) {
  return {std::floor(range.lo / step + 1e-9) * step, std::ceil(range.hi / step - 1e-9) * step};
}

cv::Size TextSize(const std::string& text, double scale, int thickness = 1) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, thickness, &baseline);
}

void PutText(cv::Mat* image, const std::string& text, cv::Point origin, double scale,
             const cv::Scalar& colour, int thickness = 1) {
  cv::putText(*image, text, origin, kFont, scale, colour, thickness, cv::LINE_AA);
}

// Text rotated 90 degrees counter-clockwise, centred vertically on `centre_y`, left edge at x.
void PutVerticalText(cv::Mat* image, const std::string& text, int x, int centre_y, double scale) {
  const cv::Size size = TextSize(text, scale);
  cv::Mat strip(size.height + 8, size.width + 4, CV_8UC3, kWhite);
  PutText(&strip, text, {2, size.height + 2}, scale, kBlack);
  cv::Mat rotated;
  cv::rotate(strip, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int top = std::max(0, centre_y - rotated.rows / 2);
  const cv::Rect target(x, top, rotated.cols, std::min(rotated.rows, image->rows - top));
  if (target.x + target.width > image->cols || target.height <= 0) return;
  rotated(cv::Rect(0, 0, target.width, target.height)).copyTo((*image)(target));
}

struct PlotSpec {
  std::string title, x_label, y_label;
  std::vector<PlotSeries> series;
  std::optional<Range> x_range, y_range;  // fixed ranges (the OTB plots), else from the data
};

cv::Mat Draw(const PlotSpec& spec, cv::Size size) {
  size.width = std::max(size.width, kMinWidthPx);
  size.height = std::max(size.height, kMinHeightPx);
  cv::Mat image(size, CV_8UC3, kWhite);

  const Range x_data = spec.x_range.value_or(DataRange(spec.series, true));
  const Range y_data = spec.y_range.value_or(DataRange(spec.series, false));
  const double x_step = NiceStep(x_data.hi - x_data.lo, kTargetTickCount);
  const double y_step = NiceStep(y_data.hi - y_data.lo, kTargetTickCount);
  const Range x_axis = spec.x_range ? x_data : RoundToTicks(x_data, x_step);
  const Range y_axis = spec.y_range ? y_data : RoundToTicks(y_data, y_step);

  // Margins from the widest tick label so nothing is clipped.
  int y_tick_width = 0;
  for (double v = y_axis.lo; v <= y_axis.hi + y_step * 1e-6; v += y_step) {
    y_tick_width = std::max(y_tick_width, TextSize(TickLabel(v, y_step), kTickFontScale).width);
  }
  const int label_height = TextSize("Ag", kLabelFontScale).height;
  const int left = 16 + label_height + 10 + y_tick_width + 8;
  const int right = 24;
  const int top = 20 + TextSize("Ag", kTitleFontScale).height + 16;
  const int bottom = 14 + TextSize("0", kTickFontScale).height + 12 + label_height + 14;
  const cv::Rect plot(left, top, size.width - left - right, size.height - top - bottom);

  auto to_px = [&](double x, double y) {
    const double u = (x - x_axis.lo) / (x_axis.hi - x_axis.lo);
    const double v = (y - y_axis.lo) / (y_axis.hi - y_axis.lo);
    return cv::Point2d(plot.x + u * plot.width, plot.y + plot.height - v * plot.height);
  };

  // Grid and ticks.
  for (double x = x_axis.lo; x <= x_axis.hi + x_step * 1e-6; x += x_step) {
    const int px = static_cast<int>(std::lround(to_px(x, y_axis.lo).x));
    cv::line(image, {px, plot.y}, {px, plot.y + plot.height}, kGrid, 1);
    cv::line(image, {px, plot.y + plot.height}, {px, plot.y + plot.height + 5}, kAxis, 1);
    const std::string label = TickLabel(x, x_step);
    const cv::Size text = TextSize(label, kTickFontScale);
    PutText(&image, label, {px - text.width / 2, plot.y + plot.height + 10 + text.height},
            kTickFontScale, kBlack);
  }
  for (double y = y_axis.lo; y <= y_axis.hi + y_step * 1e-6; y += y_step) {
    const int py = static_cast<int>(std::lround(to_px(x_axis.lo, y).y));
    cv::line(image, {plot.x, py}, {plot.x + plot.width, py}, kGrid, 1);
    cv::line(image, {plot.x - 5, py}, {plot.x, py}, kAxis, 1);
    const std::string label = TickLabel(y, y_step);
    const cv::Size text = TextSize(label, kTickFontScale);
    PutText(&image, label, {plot.x - 8 - text.width, py + text.height / 2}, kTickFontScale, kBlack);
  }
  cv::rectangle(image, plot, kAxis, 1);

  // Curves, clipped to the plot box; a non-finite value breaks the line.
  cv::Mat clip = image(plot);
  cv::Mat curve_mask = cv::Mat::zeros(plot.size(), CV_8UC1);  // where curves are, for the legend
  for (std::size_t s = 0; s < spec.series.size(); ++s) {
    const PlotSeries& series = spec.series[s];
    const cv::Scalar colour = kPalette[s % std::size(kPalette)];
    const std::size_t n = std::min(series.x.size(), series.y.size());
    for (std::size_t i = 1; i < n; ++i) {
      if (!std::isfinite(series.x[i - 1]) || !std::isfinite(series.y[i - 1]) ||
          !std::isfinite(series.x[i]) || !std::isfinite(series.y[i])) {
        continue;
      }
      // Sub-pixel endpoints (shift = 4 bits) keep steep curves smooth.
      constexpr int kShift = 4;
      auto fixed = [&](double x, double y) {
        const cv::Point2d p = to_px(x, y) - cv::Point2d(plot.x, plot.y);
        return cv::Point(static_cast<int>(std::lround(p.x * (1 << kShift))),
                         static_cast<int>(std::lround(p.y * (1 << kShift))));
      };
      cv::line(clip, fixed(series.x[i - 1], series.y[i - 1]), fixed(series.x[i], series.y[i]),
               colour, 2, cv::LINE_AA, kShift);
      cv::line(curve_mask, fixed(series.x[i - 1], series.y[i - 1]), fixed(series.x[i], series.y[i]),
               255, 3, cv::LINE_8, kShift);
    }
    if (n == 1 && std::isfinite(series.x[0]) && std::isfinite(series.y[0])) {
      cv::circle(image, to_px(series.x[0], series.y[0]), 3, colour, cv::FILLED, cv::LINE_AA);
    }
  }

  // Legend where it hides the least of the curves.
  if (!spec.series.empty()) {
    constexpr int kSwatchPx = 22;
    constexpr int kPadPx = 8;
    const int row_height = TextSize("Ag", kLegendFontScale).height + 9;
    int text_width = 0;
    for (const PlotSeries& s : spec.series) {
      text_width = std::max(text_width, TextSize(s.name, kLegendFontScale).width);
    }
    const cv::Size box_size(kPadPx * 3 + kSwatchPx + text_width,
                            kPadPx * 2 + row_height * static_cast<int>(spec.series.size()) - 4);
    // Candidates: the four corners first (where readers look), then a grid over the plot; the
    // one hiding the fewest curve pixels wins, ties to the earliest.
    const int x_lo = plot.x + 10;
    const int y_lo = plot.y + 10;
    const int x_hi = std::max(x_lo, plot.x + plot.width - box_size.width - 10);
    const int y_hi = std::max(y_lo, plot.y + plot.height - box_size.height - 10);
    std::vector<cv::Point> candidates = {{x_hi, y_lo}, {x_hi, y_hi}, {x_lo, y_hi}, {x_lo, y_lo}};
    constexpr int kGridSteps = 8;
    for (int gy = 0; gy <= kGridSteps; ++gy) {
      for (int gx = 0; gx <= kGridSteps; ++gx) {
        candidates.push_back(
            {x_lo + (x_hi - x_lo) * gx / kGridSteps, y_lo + (y_hi - y_lo) * gy / kGridSteps});
      }
    }
    const cv::Rect plot_area(0, 0, plot.width, plot.height);
    cv::Rect best;
    int best_count = std::numeric_limits<int>::max();
    for (const cv::Point& corner : candidates) {
      const cv::Rect box(corner, box_size);
      const cv::Rect in_plot = (box - plot.tl()) & plot_area;
      const int count = in_plot.area() > 0 ? cv::countNonZero(curve_mask(in_plot)) : 0;
      if (count < best_count) {
        best_count = count;
        best = box & cv::Rect(0, 0, image.cols, image.rows);
      }
    }
    cv::Mat area = image(best);
    cv::Mat faded;
    cv::addWeighted(area, 0.25, cv::Mat(area.size(), area.type(), kWhite), 0.75, 0.0, faded);
    faded.copyTo(area);
    cv::rectangle(image, best, cv::Scalar(180, 180, 180), 1);
    for (std::size_t s = 0; s < spec.series.size(); ++s) {
      const int y = best.y + kPadPx + row_height * static_cast<int>(s) + row_height / 2 - 2;
      const cv::Scalar colour = kPalette[s % std::size(kPalette)];
      cv::line(image, {best.x + kPadPx, y}, {best.x + kPadPx + kSwatchPx, y}, colour, 2,
               cv::LINE_AA);
      const int text_height = TextSize("Ag", kLegendFontScale).height;
      PutText(&image, spec.series[s].name, {best.x + kPadPx * 2 + kSwatchPx, y + text_height / 2},
              kLegendFontScale, kBlack);
    }
  }

  // Title and axis labels.
  const cv::Size title = TextSize(spec.title, kTitleFontScale, 2);
  PutText(&image, spec.title, {(size.width - title.width) / 2, 20 + title.height}, kTitleFontScale,
          kBlack, 2);
  const cv::Size x_label = TextSize(spec.x_label, kLabelFontScale);
  PutText(&image, spec.x_label, {plot.x + (plot.width - x_label.width) / 2, size.height - 14},
          kLabelFontScale, kBlack);
  PutVerticalText(&image, spec.y_label, 12, plot.y + plot.height / 2, kLabelFontScale);
  return image;
}

std::string Fixed3(double value) {
  if (!std::isfinite(value)) return "-";
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.3f", value);
  return buffer;
}

std::string NameOf(const SequenceMetrics& run, std::size_t index) {
  return run.name.empty() ? "run" + std::to_string(index + 1) : run.name;
}

// Run indices sorted best first by `score`, as OTB orders its legends.
template <typename Score>
std::vector<std::size_t> RankRuns(const std::vector<SequenceMetrics>& runs, Score score) {
  std::vector<std::size_t> order(runs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return score(runs[a]) > score(runs[b]); });
  return order;
}

}  // namespace

cv::Mat DrawLinePlot(const std::string& title, const std::string& x_label,
                     const std::string& y_label, const std::vector<PlotSeries>& series,
                     cv::Size size) {
  PlotSpec spec{title, x_label, y_label, series, std::nullopt, std::nullopt};
  return Draw(spec, size);
}

cv::Mat DrawPrecisionPlot(const std::vector<SequenceMetrics>& runs, cv::Size size) {
  PlotSpec spec;
  spec.title = "Precision plot (one-pass, initialised from frame-0 truth)";
  spec.x_label = "centre error threshold (px)";
  spec.y_label = "share of frames within threshold";
  spec.x_range = Range{0.0, 50.0};
  spec.y_range = kShareAxis;
  const std::vector<double> thresholds = PrecisionCurveThresholdsPx();
  for (std::size_t i :
       RankRuns(runs, [](const SequenceMetrics& m) { return m.precision_at_2px; })) {
    const SequenceMetrics& run = runs[i];
    spec.series.push_back({NameOf(run, i) + "  P@1 " + Fixed3(run.precision_at_1px) + "  P@2 " +
                               Fixed3(run.precision_at_2px) + "  P@5 " +
                               Fixed3(run.precision_at_5px),
                           thresholds, run.precision_curve});
  }
  return Draw(spec, size);
}

cv::Mat DrawSuccessPlot(const std::vector<SequenceMetrics>& runs, cv::Size size) {
  PlotSpec spec;
  spec.title = "Success plot (one-pass, initialised from frame-0 truth)";
  spec.x_label = "overlap (IoU) threshold";
  spec.y_label = "share of frames with IoU > threshold";
  spec.x_range = Range{0.0, 1.0};
  spec.y_range = kShareAxis;
  const std::vector<double> thresholds = SuccessCurveThresholds();
  for (std::size_t i : RankRuns(runs, [](const SequenceMetrics& m) { return m.success_auc; })) {
    const SequenceMetrics& run = runs[i];
    spec.series.push_back(
        {NameOf(run, i) + "  AUC " + Fixed3(run.success_auc), thresholds, run.success_curve});
  }
  return Draw(spec, size);
}

void WritePng(const std::string& path, const cv::Mat& image) {
  bool written = false;
  try {
    written = !image.empty() && cv::imwrite(path, image);
  } catch (const cv::Exception& error) {
    throw std::runtime_error(path + ": cannot write PNG (" + error.msg + ")");
  }
  if (!written) throw std::runtime_error(path + ": cannot write PNG");
}

}  // namespace sphere
