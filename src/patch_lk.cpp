#include "sphere/internal/patch_lk.hpp"

#include <algorithm>
#include <cmath>

#include "sphere/internal/scratch_mat.hpp"

namespace sphere::internal {
namespace {

constexpr int kMaxWindow = 31;

// Reflect-101 border, as OpenCV's default.
inline int Reflect(int i, int n) {
  if (i < 0) return std::min(-i, n - 1);
  if (i >= n) return std::max(2 * n - 2 - i, 0);
  return i;
}

// Copies `src` (CV_32F) into `padded` with a one-pixel reflect-101 border, so the 3x3 and
// 5-tap filters below run branch-free (and vectorised) loops over the interior.
void PadReflect(const cv::Mat& src, int border, cv::Mat* padded) {
  const int w = src.cols, h = src.rows;
  padded->create(h + 2 * border, w + 2 * border, CV_32F);
  for (int r = -border; r < h + border; ++r) {
    const float* s = src.ptr<float>(Reflect(r, h));
    float* d = padded->ptr<float>(r + border) + border;
    std::copy(s, s + w, d);
    for (int b = 1; b <= border; ++b) {
      d[-b] = s[Reflect(-b, w)];
      d[w - 1 + b] = s[Reflect(w - 1 + b, w)];
    }
  }
}

// 5-tap binomial [1 4 6 4 1] / 16 low-pass and 2x decimation, as cv::pyrDown.
void Downsample(const cv::Mat& src, cv::Mat* padded, cv::Mat* tmp, cv::Mat* dst) {
  const int w = src.cols, h = src.rows;
  const int dw = (w + 1) / 2, dh = (h + 1) / 2;
  PadReflect(src, 2, padded);
  tmp->create(h + 4, dw, CV_32F);
  dst->create(dh, dw, CV_32F);
  for (int r = 0; r < h + 4; ++r) {
    const float* s = padded->ptr<float>(r) + 2;
    float* t = tmp->ptr<float>(r);
    for (int c = 0; c < dw; ++c) {
      const float* q = s + 2 * c;
      t[c] = (q[-2] + 4.0f * q[-1] + 6.0f * q[0] + 4.0f * q[1] + q[2]) * (1.0f / 16.0f);
    }
  }
  for (int r = 0; r < dh; ++r) {
    const float* t0 = tmp->ptr<float>(2 * r);
    const float* t1 = tmp->ptr<float>(2 * r + 1);
    const float* t2 = tmp->ptr<float>(2 * r + 2);
    const float* t3 = tmp->ptr<float>(2 * r + 3);
    const float* t4 = tmp->ptr<float>(2 * r + 4);
    float* d = dst->ptr<float>(r);
    for (int c = 0; c < dw; ++c) {
      d[c] = (t0[c] + 4.0f * t1[c] + 6.0f * t2[c] + 4.0f * t3[c] + t4[c]) * (1.0f / 16.0f);
    }
  }
}

// Scharr derivatives (3, 10, 3) / 32: intensity per px.
void Gradients(const cv::Mat& img, cv::Mat* padded, cv::Mat* gx, cv::Mat* gy) {
  const int w = img.cols, h = img.rows;
  PadReflect(img, 1, padded);
  gx->create(h, w, CV_32F);
  gy->create(h, w, CV_32F);
  for (int r = 0; r < h; ++r) {
    const float* a = padded->ptr<float>(r) + 1;
    const float* b = padded->ptr<float>(r + 1) + 1;
    const float* c = padded->ptr<float>(r + 2) + 1;
    float* ox = gx->ptr<float>(r);
    float* oy = gy->ptr<float>(r);
    for (int x = 0; x < w; ++x) {
      ox[x] = (3.0f * (a[x + 1] - a[x - 1]) + 10.0f * (b[x + 1] - b[x - 1]) +
               3.0f * (c[x + 1] - c[x - 1])) *
              (1.0f / 32.0f);
      oy[x] =
          (3.0f * (c[x - 1] - a[x - 1]) + 10.0f * (c[x] - a[x]) + 3.0f * (c[x + 1] - a[x + 1])) *
          (1.0f / 32.0f);
    }
  }
}

// Bilinear samples of the win x win window centred on `p` into `out` (row-major). Inside the
// image the rows are contiguous loops the compiler vectorises; a window reaching over the
// border clamps its indices (replicated border).
void SampleWindow(const cv::Mat& img, const cv::Point2f& p, int win, float* out) {
  const int half = win / 2;
  const float fx = std::floor(p.x), fy = std::floor(p.y);
  const int x0 = static_cast<int>(fx) - half, y0 = static_cast<int>(fy) - half;
  const float ax = p.x - fx, ay = p.y - fy;
  const float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
  if (x0 >= 0 && y0 >= 0 && x0 + win < img.cols && y0 + win < img.rows) {
    const std::size_t step = img.step1();
    const float* row = img.ptr<float>(y0) + x0;
    for (int i = 0; i < win; ++i, row += step, out += win) {
      const float* r0 = row;
      const float* r1 = row + step;
      for (int j = 0; j < win; ++j) {
        out[j] = w00 * r0[j] + w01 * r0[j + 1] + w10 * r1[j] + w11 * r1[j + 1];
      }
    }
    return;
  }
  int c0[kMaxWindow], c1[kMaxWindow];
  for (int j = 0; j < win; ++j) {
    c0[j] = std::clamp(x0 + j, 0, img.cols - 1);
    c1[j] = std::clamp(x0 + j + 1, 0, img.cols - 1);
  }
  for (int i = 0; i < win; ++i, out += win) {
    const float* r0 = img.ptr<float>(std::clamp(y0 + i, 0, img.rows - 1));
    const float* r1 = img.ptr<float>(std::clamp(y0 + i + 1, 0, img.rows - 1));
    for (int j = 0; j < win; ++j) {
      out[j] = w00 * r0[c0[j]] + w01 * r0[c1[j]] + w10 * r1[c0[j]] + w11 * r1[c1[j]];
    }
  }
}

}  // namespace

void LkPyramid::Build(const cv::Mat& patch8, int levels) {
  constexpr std::size_t kMaxCount = 6;  // levels 0..5
  constexpr std::size_t kImagesPerLevel = 6;
  levels_ = std::clamp(levels, 0, 5);
  const std::size_t count = static_cast<std::size_t>(levels_) + 1;
  if (images_.size() < kMaxCount) {
    // Sized for the most levels at once, so a larger patch later does not grow them.
    images_.resize(kMaxCount);
    grad_x_.resize(kMaxCount);
    grad_y_.resize(kMaxCount);
    padded_.resize(2 * kMaxCount);
    blurred_.resize(kMaxCount);
    storage_.resize(kImagesPerLevel * kMaxCount);
  }
  // Scratch per level and filter: a buffer shared between sizes would be reallocated on
  // every call. Each image is first laid over its grow-only storage (see ScratchMat) at the
  // size the filters below create it with, so their create() keeps it: the patch size follows
  // the marker's radius and changes with every re-seed.
  auto storage = [&](std::size_t level, std::size_t k) {
    return &storage_[kImagesPerLevel * level + k];
  };
  cv::Size size = patch8.size();
  for (std::size_t l = 0; l < count; ++l) {
    if (l > 0) {
      const cv::Size previous = size;
      size = cv::Size((previous.width + 1) / 2, (previous.height + 1) / 2);
      padded_[2 * l] =
          ScratchMat(storage(l, 0), cv::Size(previous.width + 4, previous.height + 4), CV_32F);
      blurred_[l] = ScratchMat(storage(l, 1), cv::Size(size.width, previous.height + 4), CV_32F);
    }
    images_[l] = ScratchMat(storage(l, 2), size, CV_32F);
    padded_[2 * l + 1] =
        ScratchMat(storage(l, 3), cv::Size(size.width + 2, size.height + 2), CV_32F);
    grad_x_[l] = ScratchMat(storage(l, 4), size, CV_32F);
    grad_y_[l] = ScratchMat(storage(l, 5), size, CV_32F);
  }
  patch8.convertTo(images_[0], CV_32F);
  for (std::size_t l = 1; l < count; ++l) {
    Downsample(images_[l - 1], &padded_[2 * l], &blurred_[l], &images_[l]);
  }
  for (std::size_t l = 0; l < count; ++l) {
    Gradients(images_[l], &padded_[2 * l + 1], &grad_x_[l], &grad_y_[l]);
  }
}

bool TrackLk(const LkPyramid& prev, const LkPyramid& next, const cv::Point2f& from, cv::Point2f* to,
             float* error, const LkSettings& settings) {
  const int win = std::min(settings.window_size | 1, kMaxWindow);
  const int half = win / 2;
  const int area = win * win;
  const int levels = std::clamp(std::min(prev.levels(), next.levels()), 0, settings.max_level);
  float template_i[kMaxWindow * kMaxWindow], template_x[kMaxWindow * kMaxWindow],
      template_y[kMaxWindow * kMaxWindow], moved[kMaxWindow * kMaxWindow];
  const float eps_sq = static_cast<float>(settings.epsilon_px * settings.epsilon_px);
  auto outside = [half](const cv::Point2f& q, const cv::Mat& img) {
    return !(q.x >= -half && q.y >= -half && q.x <= img.cols - 1 + half &&
             q.y <= img.rows - 1 + half);  // also catches NaN
  };
  cv::Point2f flow = (*to - from) * (1.0f / static_cast<float>(1 << levels));
  for (int level = levels; level >= 0; --level) {
    const cv::Point2f p = from * (1.0f / static_cast<float>(1 << level));
    const cv::Mat& target = next.image(level);
    if (outside(p, prev.image(level))) return false;
    SampleWindow(prev.image(level), p, win, template_i);
    SampleWindow(prev.grad_x(level), p, win, template_x);
    SampleWindow(prev.grad_y(level), p, win, template_y);
    float gxx = 0.0f, gxy = 0.0f, gyy = 0.0f;
    for (int k = 0; k < area; ++k) {
      gxx += template_x[k] * template_x[k];
      gxy += template_x[k] * template_y[k];
      gyy += template_y[k] * template_y[k];
    }
    const double dxx = gxx, dxy = gxy, dyy = gyy;
    const double min_eig =
        0.5 * (dxx + dyy - std::sqrt((dxx - dyy) * (dxx - dyy) + 4.0 * dxy * dxy));
    const double det = dxx * dyy - dxy * dxy;
    if (min_eig / area < settings.min_eigenvalue || !(det > 0.0)) return false;
    const double inv_det = 1.0 / det;
    for (int it = 0; it < settings.max_iterations; ++it) {
      const cv::Point2f q = p + flow;
      if (outside(q, target)) return false;
      SampleWindow(target, q, win, moved);
      float bx = 0.0f, by = 0.0f;
      for (int k = 0; k < area; ++k) {
        const float diff = template_i[k] - moved[k];
        bx += diff * template_x[k];
        by += diff * template_y[k];
      }
      const float step_x = static_cast<float>((dyy * bx - dxy * by) * inv_det);
      const float step_y = static_cast<float>((dxx * by - dxy * bx) * inv_det);
      flow.x += step_x;
      flow.y += step_y;
      if (step_x * step_x + step_y * step_y < eps_sq) break;
    }
    if (level > 0) flow *= 2.0f;
  }
  *to = from + flow;
  if (outside(*to, next.image(0))) return false;
  // The loop ends on level 0, so the template holds the level-0 window at `from`.
  SampleWindow(next.image(0), *to, win, moved);
  float err = 0.0f;
  for (int k = 0; k < area; ++k) err += std::abs(template_i[k] - moved[k]);
  *error = err / static_cast<float>(area);
  return true;
}

}  // namespace sphere::internal
