#include "sphere/hsv_detector.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>
#include <numeric>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#include <immintrin.h>
#define SPHERE_HAVE_AVX2_PATH 1
#endif

#include "sphere/frame_format.hpp"
#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/scratch_mat.hpp"
#include "sphere/internal/signature_percentiles.hpp"

namespace sphere {

using internal::ThrowOption;

namespace {
void CheckChannel(const char* field, int value, int max) {
  if (value < 0 || value > max) {
    ThrowOption(field, value, max == 179 ? "must be in 0..179" : "must be in 0..255");
  }
}

// Mask (255 inside, 0 outside) of the `hsv` (CV_8UC3) pixels inside `sig`, hue with wrap,
// into `mask` (same size, CV_8U). The same test as cv::inRange (plus an OR for the wrap), in one
// pass and without the heap buffers inRange takes for its bounds on every call.
void SignatureMask(const cv::Mat& hsv, const HsvSignature& sig, cv::Mat* mask) {
  // One table per channel (255 where the value passes), so a pixel costs three loads and two
  // ANDs instead of six compares and branches.
  std::array<std::uint8_t, 256> hue_ok{}, sat_ok{}, val_ok{};
  for (int i = 0; i < 256; ++i) {
    const bool hue = sig.hue_min <= sig.hue_max
                         ? (i >= sig.hue_min && i <= sig.hue_max)
                         : ((i >= sig.hue_min && i <= 179) || i <= sig.hue_max);
    hue_ok[static_cast<std::size_t>(i)] = hue ? 255 : 0;
    sat_ok[static_cast<std::size_t>(i)] = i >= sig.sat_min && i <= sig.sat_max ? 255 : 0;
    val_ok[static_cast<std::size_t>(i)] = i >= sig.val_min && i <= sig.val_max ? 255 : 0;
  }
  for (int y = 0; y < hsv.rows; ++y) {
    const std::uint8_t* p = hsv.ptr<std::uint8_t>(y);
    std::uint8_t* m = mask->ptr<std::uint8_t>(y);
    for (int x = 0; x < hsv.cols; ++x, p += 3) {
      m[x] = hue_ok[p[0]] & sat_ok[p[1]] & val_ok[p[2]];
    }
  }
}

// Pixels, exclusive: the largest region MaxMinMask handles. Why: cv::cvtColor splits an image
// of 2^16 pixels or more into stripes run on OpenCV's threads, while the table loop is one
// thread; on the whole 848x480 frame the loop measured slower (detector_bench FullFrame848x480
// 4.4 -> 4.85 ms, FullFrameSixMarkersTenDistractors 3.1 -> 3.4 ms), on search windows faster.
constexpr std::size_t kMaxTableMaskPixels = std::size_t{1} << 16;

// The signature's hue window lets every hue OpenCV's 8-bit HSV produces (0..179) through.
bool PassesEveryHue(const HsvSignature& sig) {
  for (int h = 0; h <= 179; ++h) {
    if (!sig.Contains(h, sig.sat_min, sig.val_min)) return false;
  }
  return true;
}

// OpenCV's 8-bit HSV saturation of a colour, indexed [max channel * 256 + min channel]: its
// fixed-point 255 (max - min) / max depends on those two alone (hsv_detector_test compares the
// masks built on this with cv::cvtColor's over all 2^24 colours). The values are taken from
// cv::cvtColor itself, once per process, so they are its own whatever its version computes.
const std::vector<std::uint8_t>& SaturationByMaxMin() {
  static const std::vector<std::uint8_t> table = [] {
    cv::Mat bgr(256, 256, CV_8UC3);
    for (int hi = 0; hi < 256; ++hi) {
      for (int lo = 0; lo < 256; ++lo) {
        const auto top = static_cast<std::uint8_t>(hi);
        const auto bottom = static_cast<std::uint8_t>(std::min(lo, hi));
        bgr.at<cv::Vec3b>(hi, lo) = cv::Vec3b(top, bottom, bottom);
      }
    }
    cv::Mat hsv;
    cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
    std::vector<std::uint8_t> s(256 * 256);
    for (int hi = 0; hi < 256; ++hi) {
      for (int lo = 0; lo < 256; ++lo) {
        s[static_cast<std::size_t>(hi * 256 + lo)] = hsv.at<cv::Vec3b>(hi, lo)[1];
      }
    }
    return s;
  }();
  return table;
}

// Bytes a 4-byte gather at the table's last entry reads past it.
constexpr std::size_t kGatherSlack = 3;

// The verdict table (see MaxMinMask) of `sig`, which passes every hue: only S and V decide.
// One table per distinct signature in the process, shared by its detectors. Why: an engine
// builds ~80 HsvDetectors of a handful of signatures, and a 64 KB table each was ~1300 page
// faults (~5 MB, ~10 ms on a VM whose faults cost ~2 ms per MB) of every run's start-up. The
// registry holds weak references, so a table lives only while a detector uses it and a
// process trying many signatures keeps no more than it uses.
std::shared_ptr<const std::vector<std::uint8_t>> SharedMaxMinMatch(const HsvSignature& sig) {
  using Key = std::array<int, 4>;
  static std::mutex mutex;
  static std::map<Key, std::weak_ptr<const std::vector<std::uint8_t>>> tables;
  const Key key{sig.sat_min, sig.sat_max, sig.val_min, sig.val_max};
  const std::lock_guard<std::mutex> lock(mutex);
  if (auto shared = tables[key].lock()) return shared;
  const std::vector<std::uint8_t>& saturation = SaturationByMaxMin();
  // kGatherSlack zero bytes past the last entry: the AVX2 loop reads each verdict as the low
  // byte of a 4-byte gather.
  auto match = std::make_shared<std::vector<std::uint8_t>>(saturation.size() + kGatherSlack, 0);
  for (int hi = 0; hi < 256; ++hi) {
    for (int lo = 0; lo <= hi; ++lo) {
      const auto i = static_cast<std::size_t>(hi * 256 + lo);
      // Hue 0 stands for any hue: every one passes.
      (*match)[i] = sig.Contains(0, saturation[i], hi) ? 255 : 0;
    }
  }
  for (auto it = tables.begin(); it != tables.end();) {
    it = it->second.expired() ? tables.erase(it) : std::next(it);
  }
  tables[key] = match;
  return match;
}

// SignatureMask of a signature passing every hue, straight from `bgr` (CV_8UC3): V is the
// max channel and S a function of the max and the min, so a pixel's verdict is
// match[max * 256 + min] (255 or 0). Why: the HSV conversion of each search window, whose hue
// a gray marker's signature never reads, was 6 % of the tracking thread's instructions.
#if defined(SPHERE_HAVE_AVX2_PATH)
// Whether this CPU runs AVX2, asked once (MaxMinMask picks its eight-pixel loop by it).
const bool kCpuHasAvx2 = [] {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") != 0;
}();

// MaxMinMask's verdicts of one row eight pixels at a time, while the 16-byte loads stay inside
// the row's pixels; returns how many pixels it wrote. The same integers as the scalar loop: the
// channels spread to 32-bit lanes, their max and min, the index max * 256 + min and the table's
// byte there (a gather of 4 bytes, of which the low one is kept). Why: the scalar loop, three
// byte loads, four compares and a dependent table load per pixel, was ~5 % of the tracking
// thread's instructions on the athlete sample (callgrind, 107 M of 2002 M).
__attribute__((target("avx2"))) int MaxMinMaskRowAvx2(const std::uint8_t* p, int cols,
                                                      const std::uint8_t* table, std::uint8_t* m) {
  // In each 128-bit lane: pixels 0..3 of the lane's 12 bytes, one channel per 32-bit slot.
  const __m256i blue = _mm256_setr_epi8(0, -1, -1, -1, 3, -1, -1, -1, 6, -1, -1, -1, 9, -1, -1, -1,
                                        0, -1, -1, -1, 3, -1, -1, -1, 6, -1, -1, -1, 9, -1, -1, -1);
  const __m256i green =
      _mm256_setr_epi8(1, -1, -1, -1, 4, -1, -1, -1, 7, -1, -1, -1, 10, -1, -1, -1, 1, -1, -1, -1,
                       4, -1, -1, -1, 7, -1, -1, -1, 10, -1, -1, -1);
  const __m256i red = _mm256_setr_epi8(2, -1, -1, -1, 5, -1, -1, -1, 8, -1, -1, -1, 11, -1, -1, -1,
                                       2, -1, -1, -1, 5, -1, -1, -1, 8, -1, -1, -1, 11, -1, -1, -1);
  // The low byte of each 32-bit verdict, packed into the lane's first four bytes.
  const __m256i low_bytes =
      _mm256_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0, 4, 8, 12, -1,
                       -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1);
  const auto* verdicts = reinterpret_cast<const int*>(table);
  int x = 0;
  // Pixels x..x+7 load bytes 3x .. 3x+27: inside the row's 3 cols bytes while x + 10 <= cols.
  for (; x + 10 <= cols; x += 8, p += 24) {
    const __m128i first = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
    const __m128i second = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 12));
    const __m256i pixels = _mm256_inserti128_si256(_mm256_castsi128_si256(first), second, 1);
    const __m256i b = _mm256_shuffle_epi8(pixels, blue);
    const __m256i g = _mm256_shuffle_epi8(pixels, green);
    const __m256i r = _mm256_shuffle_epi8(pixels, red);
    const __m256i hi = _mm256_max_epi32(b, _mm256_max_epi32(g, r));
    const __m256i lo = _mm256_min_epi32(b, _mm256_min_epi32(g, r));
    const __m256i index = _mm256_or_si256(_mm256_slli_epi32(hi, 8), lo);
    const __m256i gathered = _mm256_i32gather_epi32(verdicts, index, 1);
    const __m256i packed = _mm256_shuffle_epi8(gathered, low_bytes);
    const auto lane0 = static_cast<std::uint32_t>(_mm256_extract_epi32(packed, 0));
    const auto lane1 = static_cast<std::uint32_t>(_mm256_extract_epi32(packed, 4));
    const std::uint64_t eight = lane0 | (static_cast<std::uint64_t>(lane1) << 32);
    std::memcpy(m + x, &eight, sizeof(eight));
  }
  return x;
}
#endif

void MaxMinMask(const cv::Mat& bgr, const std::vector<std::uint8_t>& match, cv::Mat* mask) {
  const std::uint8_t* table = match.data();
  for (int y = 0; y < bgr.rows; ++y) {
    const std::uint8_t* p = bgr.ptr<std::uint8_t>(y);
    std::uint8_t* m = mask->ptr<std::uint8_t>(y);
    int x = 0;
#if defined(SPHERE_HAVE_AVX2_PATH)
    if (kCpuHasAvx2) {
      x = MaxMinMaskRowAvx2(p, bgr.cols, table, m);
      p += 3 * x;
    }
#endif
    for (; x < bgr.cols; ++x, p += 3) {
      const int hi = std::max(p[0], std::max(p[1], p[2]));
      const int lo = std::min(p[0], std::min(p[1], p[2]));
      m[x] = table[hi * 256 + lo];
    }
  }
}

// cv::inRange of a gray (CV_8UC1) image against [lo, hi] into `mask`, without its heap buffers.
void BandMask(const cv::Mat& gray, int lo, int hi, cv::Mat* mask) {
  for (int y = 0; y < gray.rows; ++y) {
    const std::uint8_t* p = gray.ptr<std::uint8_t>(y);
    std::uint8_t* m = mask->ptr<std::uint8_t>(y);
    for (int x = 0; x < gray.cols; ++x) m[x] = p[x] >= lo && p[x] <= hi ? 255 : 0;
  }
}

// cv::erode (or cv::dilate) of `src` by the structuring element whose non-zero cells are
// `offsets` (relative to its centre) into `dst`, with OpenCV's default constant border: a pixel
// outside the image never wins the min (max). OpenCV builds a filter engine, with heap buffers,
// on every call; here each offset is one contiguous (vectorisable) min/max pass over a row.
void Morph(const cv::Mat& src, const std::vector<cv::Point>& offsets, bool erode, cv::Mat* dst) {
  const int rows = src.rows, cols = src.cols;
  for (int y = 0; y < rows; ++y) {
    std::uint8_t* d = dst->ptr<std::uint8_t>(y);
    std::fill(d, d + cols, erode ? 255 : 0);
    for (const cv::Point& o : offsets) {
      const int sy = y + o.y;
      if (sy < 0 || sy >= rows) continue;
      const std::uint8_t* s = src.ptr<std::uint8_t>(sy) + o.x;
      const int x0 = std::max(0, -o.x), x1 = std::min(cols, cols - o.x);
      if (erode) {
        for (int x = x0; x < x1; ++x) d[x] = std::min(d[x], s[x]);
      } else {
        for (int x = x0; x < x1; ++x) d[x] = std::max(d[x], s[x]);
      }
    }
  }
}

// First index in [from, end) where row[i] is non-zero (`foreground`) or zero (otherwise);
// `end` when there is none. Eight pixels at a time across uniform stretches.
int NextWhere(const std::uint8_t* row, int from, int end, bool foreground) {
  int i = from;
  const std::uint64_t uniform = foreground ? 0 : ~std::uint64_t{0};
  while (i + 8 <= end) {
    std::uint64_t word;
    std::memcpy(&word, row + i, sizeof(word));
    if (word != uniform) break;
    i += 8;
  }
  while (i < end && (row[i] != 0) != foreground) ++i;
  return i;
}

int FindRoot(const std::vector<int>& parent, int i) {
  while (parent[static_cast<std::size_t>(i)] != i) i = parent[static_cast<std::size_t>(i)];
  return i;
}

// Joins the sets of provisional labels a and b; the smaller root becomes the root, so every
// label's parent is never larger than the label (Flatten relies on it).
int Union(std::vector<int>* parent, int a, int b) {
  const int ra = FindRoot(*parent, a), rb = FindRoot(*parent, b);
  if (ra == rb) return ra;
  const int root = std::min(ra, rb);
  (*parent)[static_cast<std::size_t>(std::max(ra, rb))] = root;
  return root;
}

// Per provisional label: bounding box, pixel count and the raster index of its first 2x2 block.
enum LabelStat { kLeft, kTop, kRight, kBottom, kArea, kFirstBlock, kLabelStats };
static_assert(kLabelStats == 6, "HsvDetector::label_stats_ holds kLabelStats ints per label");

// 8-connected components of `mask` (non-zero = foreground) with the stats of
// cv::connectedComponentsWithStats (`stats` one row per label with CC_STAT_LEFT/TOP/WIDTH/
// HEIGHT/AREA, label 0 the background, whose row is left zero; no centroids); returns the label
// count, background included. `labels` (CV_32S, the mask's size) holds provisional labels
// afterwards, not final ones. Components are numbered as OpenCV's default 8-way algorithm
// (Spaghetti, on 2x2 blocks) numbers them: in the raster order of each component's first 2x2
// block, so ties in later sorts break as before. One raster pass with the classic
// neighbourhood decisions (Wu et al. 2005, SAUF), stats gathered per provisional label and
// merged after. OpenCV allocates its equivalence tables on every call; the vectors here keep
// theirs.
int ConnectedComponents(const cv::Mat& mask, cv::Mat* labels, std::vector<int>* parent,
                        std::vector<std::array<int, kLabelStats>>* label_stats,
                        std::vector<int>* roots, cv::Mat* stats_storage, cv::Mat* stats) {
  const int rows = mask.rows, cols = mask.cols;
  const int blocks_per_row = (cols + 1) / 2;
  // At most one provisional label per 2x2 block: reserving that bound keeps the tables from
  // growing (allocating) on a later, busier mask of a window no larger than this one.
  const std::size_t max_labels =
      static_cast<std::size_t>(blocks_per_row) * static_cast<std::size_t>((rows + 1) / 2) + 1;
  internal::ReserveScratch(parent, max_labels);
  internal::ReserveScratch(label_stats, max_labels);
  internal::ReserveScratch(roots, max_labels);
  internal::ScratchMat(stats_storage, cv::Size(cv::CC_STAT_MAX, static_cast<int>(max_labels)),
                       CV_32S);
  parent->clear();
  label_stats->clear();
  parent->push_back(0);
  label_stats->push_back({});
  for (int y = 0; y < rows; ++y) {
    const std::uint8_t* m = mask.ptr<std::uint8_t>(y);
    int* l = labels->ptr<int>(y);
    const int* up = y > 0 ? labels->ptr<int>(y - 1) : nullptr;
    const int block_row = (y / 2) * blocks_per_row;
    // Run by run instead of pixel by pixel (the same components; provisional labels differ,
    // which no caller reads but through `parent`): a run of foreground is one set, joined
    // with every labelled pixel above it and diagonally beyond its ends. Most of a mask is
    // long runs of either value, and a run costs one fill and one scan of the row above.
    int x = 0;
    while (x < cols) {
      const int run_start = NextWhere(m, x, cols, true);
      std::fill(l + x, l + run_start, 0);
      if (run_start >= cols) break;
      const int run_end = NextWhere(m, run_start, cols, false);  // one past the run
      int label = 0;
      if (up != nullptr) {
        const int lo = std::max(0, run_start - 1), hi = std::min(cols, run_end + 1);
        int last = 0;
        for (int u = lo; u < hi; ++u) {
          const int above = up[u];
          if (above == 0 || above == last) continue;
          last = above;
          label = label == 0 ? above : Union(parent, label, above);
        }
      }
      if (label == 0) {
        label = static_cast<int>(parent->size());
        parent->push_back(label);
        label_stats->push_back({run_start, y, run_start, y, 0, block_row + run_start / 2});
      }
      std::fill(l + run_start, l + run_end, label);
      std::array<int, kLabelStats>& st = (*label_stats)[static_cast<std::size_t>(label)];
      st[kLeft] = std::min(st[kLeft], run_start);
      st[kRight] = std::max(st[kRight], run_end - 1);
      st[kBottom] = y;  // rows come in order; kTop was set by the label's first run
      st[kArea] += run_end - run_start;
      st[kFirstBlock] = std::min(st[kFirstBlock], block_row + run_start / 2);
      x = run_end;
    }
  }
  // Parents never exceed their label, so one forward pass leaves every label on its root.
  roots->clear();
  for (std::size_t i = 1; i < parent->size(); ++i) {
    const int root = (*parent)[static_cast<std::size_t>((*parent)[i])];
    (*parent)[i] = root;
    if (static_cast<std::size_t>(root) == i) {
      roots->push_back(root);
      continue;
    }
    std::array<int, kLabelStats>& r = (*label_stats)[static_cast<std::size_t>(root)];
    const std::array<int, kLabelStats>& s = (*label_stats)[i];
    r[kLeft] = std::min(r[kLeft], s[kLeft]);
    r[kTop] = std::min(r[kTop], s[kTop]);
    r[kRight] = std::max(r[kRight], s[kRight]);
    r[kBottom] = std::max(r[kBottom], s[kBottom]);
    r[kArea] += s[kArea];
    r[kFirstBlock] = std::min(r[kFirstBlock], s[kFirstBlock]);
  }
  std::sort(roots->begin(), roots->end(), [&](int p, int q) {
    return (*label_stats)[static_cast<std::size_t>(p)][kFirstBlock] <
           (*label_stats)[static_cast<std::size_t>(q)][kFirstBlock];
  });
  const int n = static_cast<int>(roots->size()) + 1;
  *stats = internal::ScratchMat(stats_storage, cv::Size(cv::CC_STAT_MAX, n), CV_32S);
  std::fill(stats->ptr<int>(0), stats->ptr<int>(0) + cv::CC_STAT_MAX, 0);
  for (int i = 1; i < n; ++i) {
    const std::array<int, kLabelStats>& r =
        (*label_stats)[static_cast<std::size_t>((*roots)[static_cast<std::size_t>(i - 1)])];
    int* st = stats->ptr<int>(i);
    st[cv::CC_STAT_LEFT] = r[kLeft];
    st[cv::CC_STAT_TOP] = r[kTop];
    st[cv::CC_STAT_WIDTH] = r[kRight] - r[kLeft] + 1;
    st[cv::CC_STAT_HEIGHT] = r[kBottom] - r[kTop] + 1;
    st[cv::CC_STAT_AREA] = r[kArea];
  }
  return n;
}

double Percentile(std::vector<int>* values, double q) {
  if (values->empty()) return 0;
  const auto k = static_cast<std::size_t>(
      std::clamp(q, 0.0, 1.0) * static_cast<double>(values->size() - 1) + 0.5);
  std::nth_element(values->begin(), values->begin() + static_cast<std::ptrdiff_t>(k),
                   values->end());
  return (*values)[k];
}
}  // namespace

void HsvSignature::Validate() const {
  CheckChannel("HsvSignature.hue_min", hue_min, 179);
  CheckChannel("HsvSignature.hue_max", hue_max, 179);
  CheckChannel("HsvSignature.sat_min", sat_min, 255);
  CheckChannel("HsvSignature.sat_max", sat_max, 255);
  CheckChannel("HsvSignature.val_min", val_min, 255);
  CheckChannel("HsvSignature.val_max", val_max, 255);
  if (sat_min > sat_max) ThrowOption("HsvSignature.sat_min", sat_min, "must be <= sat_max");
  if (val_min > val_max) ThrowOption("HsvSignature.val_min", val_min, "must be <= val_max");
}

bool HsvSignature::Contains(int h, int s, int v) const {
  const bool hue_ok =
      hue_min <= hue_max ? (h >= hue_min && h <= hue_max) : (h >= hue_min || h <= hue_max);
  return hue_ok && s >= sat_min && s <= sat_max && v >= val_min && v <= val_max;
}

HsvSignature internal::PercentileSignature(const std::vector<cv::Mat>& frames,
                                           const std::vector<std::vector<Circle>>& circles,
                                           double coverage, bool* gray_marker) {
  if (frames.size() != circles.size()) {
    throw std::invalid_argument("EstimateSignature: " + std::to_string(frames.size()) +
                                " frames but " + std::to_string(circles.size()) +
                                " circle lists; they must match.");
  }
  if (!(coverage >= 0.5 && coverage <= 1.0)) ThrowOption("coverage", coverage, "must be in 0.5..1");
  std::vector<int> hues, sats, vals;
  cv::Mat bgr, hsv;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string problem = DescribeFrameProblem(frames[i]);
    if (!problem.empty()) throw std::invalid_argument("EstimateSignature: " + problem + ".");
    ToBgr8(frames[i], &bgr);
    cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
    for (const Circle& c : circles[i]) {
      // The rim mixes marker and background: keep the inner 80 % of the radius.
      const double rr = 0.8 * c.r;
      const int y0 = std::max(0, static_cast<int>(std::floor(c.cy - rr)));
      const int y1 = std::min(hsv.rows - 1, static_cast<int>(std::ceil(c.cy + rr)));
      const int x0 = std::max(0, static_cast<int>(std::floor(c.cx - rr)));
      const int x1 = std::min(hsv.cols - 1, static_cast<int>(std::ceil(c.cx + rr)));
      for (int y = y0; y <= y1; ++y) {
        const auto* row = hsv.ptr<cv::Vec3b>(y);
        for (int x = x0; x <= x1; ++x) {
          if ((x - c.cx) * (x - c.cx) + (y - c.cy) * (y - c.cy) > rr * rr) continue;
          hues.push_back(row[x][0]);
          sats.push_back(row[x][1]);
          vals.push_back(row[x][2]);
        }
      }
    }
  }
  if (hues.empty()) {
    throw std::invalid_argument("EstimateSignature: no labelled pixel inside the frames.");
  }
  const double tail = 0.5 * (1.0 - coverage);
  // A little slack beyond the sample's percentiles: the next frames' light and noise differ.
  constexpr int kSatMargin = 12;
  constexpr int kValMargin = 16;
  constexpr int kHueMargin = 4;
  constexpr double kGraySaturation = 45.0;  // median S below this: hue carries no information
  HsvSignature sig;
  sig.sat_min = std::max(0, static_cast<int>(Percentile(&sats, tail)) - kSatMargin);
  sig.sat_max = std::min(255, static_cast<int>(Percentile(&sats, 1.0 - tail)) + kSatMargin);
  sig.val_min = std::max(0, static_cast<int>(Percentile(&vals, tail)) - kValMargin);
  sig.val_max = std::min(255, static_cast<int>(Percentile(&vals, 1.0 - tail)) + kValMargin);
  const double median_sat = Percentile(&sats, 0.5);
  *gray_marker = median_sat < kGraySaturation;
  if (*gray_marker) {
    sig.hue_min = 0;
    sig.hue_max = 179;
    sig.sat_min = 0;
    return sig;
  }
  // Shortest circular hue arc holding `coverage` of the pixels.
  std::array<int, 180> histogram{};
  for (int h : hues) ++histogram[static_cast<std::size_t>(std::clamp(h, 0, 179))];
  const auto needed = static_cast<long>(std::ceil(coverage * static_cast<double>(hues.size())));
  int best_start = 0, best_width = 180;
  for (int start = 0; start < 180; ++start) {
    long count = 0;
    for (int width = 1; width <= 180; ++width) {
      count += histogram[static_cast<std::size_t>((start + width - 1) % 180)];
      if (count >= needed) {
        if (width < best_width) {
          best_width = width;
          best_start = start;
        }
        break;
      }
    }
  }
  if (best_width + 2 * kHueMargin >= 180) {
    sig.hue_min = 0;
    sig.hue_max = 179;
  } else {
    sig.hue_min = ((best_start - kHueMargin) % 180 + 180) % 180;
    sig.hue_max = (best_start + best_width - 1 + kHueMargin) % 180;
  }
  return sig;
}

HsvSignature EstimateSignature(const std::vector<cv::Mat>& frames,
                               const std::vector<std::vector<Circle>>& circles, double coverage) {
  bool gray_marker = false;
  HsvSignature sig = internal::PercentileSignature(frames, circles, coverage, &gray_marker);
  if (gray_marker) return sig;
  // A coloured marker's hue is its identity, its brightness is the light's: V scales with the
  // irradiance (its own shaded limb, a table's or a player's shadow, auto exposure), so a V
  // window learned from a few frames under one light excludes the marker in shade. Shade also
  // desaturates it a little (what light remains is the ambient light, largely white from walls
  // and floor, and the sensor's noise floor weighs more).
  // Measured on the real av1 clip (signatures from frames 0..9, full-frame detection on all
  // 63): recall 0.549 -> 0.648 at <= 3 px, precision 0.649 -> 0.686; a pink ball in the
  // table's shadow (frames 32..37) reads V 58..106 (p10..p90) against a learned floor of 105.
  constexpr double kShadeValueShare = 0.5;       // V floor: half the learned one (half the light)
  constexpr double kShadeSaturationShare = 0.8;  // S floor: 0.8 of the learned one
  sig.val_min = static_cast<int>(kShadeValueShare * sig.val_min);
  sig.val_max = 255;  // more light: V rises to saturation (a highlight leaves S anyway)
  sig.sat_min = static_cast<int>(kShadeSaturationShare * sig.sat_min);
  return sig;
}

void HsvDetector::Options::Validate() const {
  signature.Validate();
  for (const HsvSignature& s : extra_signatures) s.Validate();
  if (morphology_kernel_px < 0 || morphology_kernel_px > 31 ||
      (morphology_kernel_px > 1 && morphology_kernel_px % 2 == 0)) {
    ThrowOption("HsvDetector::Options.morphology_kernel_px", morphology_kernel_px,
                "must be 0, 1 or odd in 3..31");
  }
  if (!(min_radius_px > 0)) {
    ThrowOption("HsvDetector::Options.min_radius_px", min_radius_px, "must be > 0");
  }
  if (!(max_radius_px >= min_radius_px && max_radius_px <= 1000)) {
    ThrowOption("HsvDetector::Options.max_radius_px", max_radius_px,
                "must be >= min_radius_px and <= 1000");
  }
  if (!(min_fill_ratio >= 0 && min_fill_ratio <= 1)) {
    ThrowOption("HsvDetector::Options.min_fill_ratio", min_fill_ratio, "must be in 0..1");
  }
  if (downscale < 1 || downscale > 8) {
    ThrowOption("HsvDetector::Options.downscale", downscale, "must be in 1..8");
  }
  if (max_candidates < 1 || max_candidates > 10000) {
    ThrowOption("HsvDetector::Options.max_candidates", max_candidates, "must be in 1..10000");
  }
  if (!(split_max_ring_share >= 0 && split_max_ring_share <= 1)) {
    ThrowOption("HsvDetector::Options.split_max_ring_share", split_max_ring_share,
                "must be in 0..1");
  }
  if (!(split_erosion_share >= 0.1 && split_erosion_share <= 0.95)) {
    ThrowOption("HsvDetector::Options.split_erosion_share", split_erosion_share,
                "must be in 0.1..0.95");
  }
}

HsvDetector::HsvDetector(const Options& options) : options_(options) {
  options_.Validate();
  merged_boxes_.reserve(kMaxMergedBoxes);
  smears_.reserve(static_cast<std::size_t>(options_.max_candidates));
  const HsvSignature& sig = options_.signature;
  if (options_.extra_signatures.empty() && PassesEveryHue(sig)) {
    max_min_match_ = SharedMaxMinMatch(sig);
  }
  if (options_.morphology_kernel_px > 1) {
    kernel_ = cv::getStructuringElement(
        cv::MORPH_ELLIPSE, cv::Size(options_.morphology_kernel_px, options_.morphology_kernel_px));
    const cv::Point anchor(kernel_.cols / 2, kernel_.rows / 2);
    for (int y = 0; y < kernel_.rows; ++y) {
      for (int x = 0; x < kernel_.cols; ++x) {
        if (kernel_.at<std::uint8_t>(y, x) != 0)
          kernel_offsets_.push_back(cv::Point(x, y) - anchor);
      }
    }
  }
}

void HsvDetector::ComputeMask(const cv::Mat& frame, const cv::Rect& roi) {
  internal::CheckFrameAndRoi("HsvDetector::ComputeMask", frame, roi);
  roi_ = roi;
  const int scale = options_.downscale;
  const cv::Mat view = frame(roi);
  const bool gray = view.channels() == 1;
  const cv::Mat* src = &view;
  if (view.depth() != CV_8U) {
    if (gray) {
      view.convertTo(bgr_, CV_8U, 1.0 / 256.0);
    } else {
      ToBgr8(view, &bgr_);
    }
    src = &bgr_;
  } else if (view.channels() == 4) {
    ToBgr8(view, &bgr_);
    src = &bgr_;
  }
  if (scale > 1) {
    small_ = internal::ScratchMat(
        &small_storage_, cv::Size(std::max(1, roi.width / scale), std::max(1, roi.height / scale)),
        src->type());
    cv::resize(*src, small_, small_.size(), 0, 0, cv::INTER_AREA);
    src = &small_;
  }
  src_view_ = *src;  // a header: the pixels stay owned by the frame or bgr_/small_
  raw_mask_ = internal::ScratchMat(&raw_mask_storage_, src->size(), CV_8U);
  if (gray) {
    hsv_.release();
    // Only V is observable on a gray frame: V of a gray pixel is its value.
    auto band = [&](const HsvSignature& s, cv::Mat* m) { BandMask(*src, s.val_min, s.val_max, m); };
    band(options_.signature, &raw_mask_);
    for (const HsvSignature& s : options_.extra_signatures) {
      tmp_mask_ = internal::ScratchMat(&tmp_mask_storage_, src->size(), CV_8U);
      band(s, &tmp_mask_);
      cv::bitwise_or(raw_mask_, tmp_mask_, raw_mask_);
    }
  } else if (max_min_match_ != nullptr && src->total() < kMaxTableMaskPixels) {
    hsv_ = cv::Mat();  // not needed: one signature, and its verdict needs no hue
    MaxMinMask(*src, *max_min_match_, &raw_mask_);
  } else {
    hsv_ = internal::ScratchMat(&hsv_storage_, src->size(), CV_8UC3);
    cv::cvtColor(*src, hsv_, cv::COLOR_BGR2HSV);
    SignatureMask(hsv_, options_.signature, &raw_mask_);
    for (const HsvSignature& s : options_.extra_signatures) {
      mask_ = internal::ScratchMat(&mask_storage_, src->size(), CV_8U);
      SignatureMask(hsv_, s, &mask_);
      cv::bitwise_or(raw_mask_, mask_, raw_mask_);
    }
  }
}

void HsvDetector::Detect(const cv::Mat& frame, const cv::Rect& roi,
                         std::vector<CircleCandidate>* out, std::size_t used) {
  internal::CheckFrameAndRoi("HsvDetector::Detect", frame, roi);
  ComputeMask(frame, roi);
  DetectWithLastMask(frame, roi, out, used);
}

void HsvDetector::DetectWithLastMask(const cv::Mat& frame, const cv::Rect& roi,
                                     std::vector<CircleCandidate>* out, std::size_t used) {
  internal::CheckFrameAndRoi("HsvDetector::Detect", frame, roi);
  if (roi != roi_ || raw_mask_.empty()) ComputeMask(frame, roi);
  split_.clear();
  smears_.clear();
  merged_boxes_.clear();
  // Split discs follow every whole component in `out`: once the whole ones reach `used`, the
  // caller drops every split disc, and their search (erosions and labellings of the merged
  // components, a third of a cluttered full-frame call) would be wasted.
  const std::size_t split_below =
      used >= kAllCandidates - out->size() ? kAllCandidates : out->size() + used;
  if (options_.extra_signatures.empty()) {
    ComponentsOf(raw_mask_, roi, out, split_below);
    out->insert(out->end(), split_.begin(), split_.end());
    out->insert(out->end(), smears_.begin(), smears_.end());
    return;
  }
  // Each signature on its own: a marker of one colour touching a surface of another's colour
  // (a white ball on a white table next to an orange one) must not merge into one blob.
  const bool gray = hsv_.empty() || frame.channels() == 1;
  for (std::size_t k = 0; k <= options_.extra_signatures.size(); ++k) {
    const HsvSignature& sig = k == 0 ? options_.signature : options_.extra_signatures[k - 1];
    sig_mask_ = internal::ScratchMat(&sig_mask_storage_, src_view_.size(), CV_8U);
    if (gray) {
      BandMask(src_view_, sig.val_min, sig.val_max, &sig_mask_);
    } else {
      SignatureMask(hsv_, sig, &sig_mask_);
    }
    ComponentsOf(sig_mask_, roi, out, split_below);
  }
  // Discs split out of merged components after every signature's whole ones: they are the
  // weaker evidence, and a caller refining only the first candidates should reach those first.
  // Smears last: the coarsest evidence (no rim to refine), and a component taken for one may
  // also be a marker merged with a strip of its colour, which the split discs look for.
  out->insert(out->end(), split_.begin(), split_.end());
  out->insert(out->end(), smears_.begin(), smears_.end());
}

namespace {
// See Options::place_clipped_discs. A component's box (x, y, w, h) in a mask of `size`: true
// when one edge of the mask cuts it, with *r and the centre on the cut axis (pixel centres) of
// the disc it is the visible part of, and *visible_share, the share of that disc's area in view.
bool ClippedDisc(int x, int y, int w, int h, const cv::Size& size, double* cx, double* cy,
                 double* r, double* visible_share) {
  const bool cut_left = x == 0, cut_right = x + w >= size.width;
  const bool cut_top = y == 0, cut_bottom = y + h >= size.height;
  // Half the disc or more in view (the extent along the edge is then its diameter) and less
  // than all of it. With less in view the radius would come from the cap's chord and depth,
  // which a strip along the edge (a door frame, a shelf) fits as well as a ball: measured on
  // the real av1 clip, such fits turned a strip at the top edge into a 30 px disc.
  const bool vertical_cut = cut_top != cut_bottom && !cut_left && !cut_right && h < w && 2 * h >= w;
  const bool horizontal_cut =
      cut_left != cut_right && !cut_top && !cut_bottom && w < h && 2 * w >= h;
  if (!vertical_cut && !horizontal_cut) return false;
  // As for a whole disc's box, the extent is a pixel more than the diameter (both rim pixels
  // pass the mask): the radius is half of one pixel less, and the centre lies that far in from
  // the uncut end's last pixel.
  const double radius = 0.5 * ((vertical_cut ? w : h) - 1);
  // Share in view: a circular segment of height `depth` (its chord at distance d from the centre).
  const double depth = (vertical_cut ? h : w) - 0.5;
  const double d = radius - depth;
  const double cap = radius * radius * std::acos(std::clamp(d / radius, -1.0, 1.0)) -
                     d * std::sqrt(std::max(0.0, radius * radius - d * d));
  *r = radius;
  *visible_share = std::clamp(cap / (CV_PI * radius * radius), 0.0, 1.0);
  if (vertical_cut) {
    *cy = cut_top ? (y + h - 1) - radius : y + radius;
  } else {
    *cx = cut_left ? (x + w - 1) - radius : x + radius;
  }
  return true;
}
}  // namespace

void HsvDetector::ComponentsOf(const cv::Mat& raw, const cv::Rect& roi,
                               std::vector<CircleCandidate>* out, std::size_t split_below) {
  const int scale = options_.downscale;
  mask_ = internal::ScratchMat(&mask_storage_, raw.size(), CV_8U);
  if (!kernel_.empty()) {
    // Opening removes speckle from noise and texture; closing fills specular holes.
    tmp_mask_ = internal::ScratchMat(&tmp_mask_storage_, raw.size(), CV_8U);
    morph_ = internal::ScratchMat(&morph_storage_, raw.size(), CV_8U);
    Morph(raw, kernel_offsets_, true, &morph_);
    Morph(morph_, kernel_offsets_, false, &tmp_mask_);
    Morph(tmp_mask_, kernel_offsets_, false, &morph_);
    Morph(morph_, kernel_offsets_, true, &mask_);
  } else {
    raw.copyTo(mask_);
  }
  labels_ = internal::ScratchMat(&labels_storage_, raw.size(), CV_32S);
  const int n = ConnectedComponents(mask_, &labels_, &parent_, &label_stats_, &roots_,
                                    &stats_storage_, &stats_);
  order_.clear();
  internal::ReserveScratch(&order_, parent_.capacity());
  merged_.clear();
  const double min_r = options_.min_radius_px / scale;
  const double max_r = options_.max_radius_px / scale;
  for (int i = 1; i < n; ++i) {
    const int w = stats_.at<int>(i, cv::CC_STAT_WIDTH);
    const int h = stats_.at<int>(i, cv::CC_STAT_HEIGHT);
    const double r = 0.5 * std::max(w, h);
    if (r < min_r) continue;
    const double area = stats_.at<int>(i, cv::CC_STAT_AREA);
    const double fill = area / (CV_PI * r * r);
    // A smear may also pass as a disc (a short one) or not (a long one, too ragged): it is
    // proposed besides, as what it may be.
    CircleCandidate smear;
    if (options_.find_smears &&
        smears_.size() < static_cast<std::size_t>(options_.max_candidates) &&
        SmearOf(i, roi, &smear)) {
      smear.colour_score = ColourScore(smear.circle);
      smears_.push_back(smear);
    }
    if (r > max_r || fill < options_.min_fill_ratio) {
      if (area >= CV_PI * min_r * min_r) {
        if (options_.split_merged_components) merged_.push_back(i);
        RecordMergedBox(i, roi);
      }
      continue;
    }
    order_.push_back(i);
  }
  std::sort(order_.begin(), order_.end(), [&](int a, int b) {
    return stats_.at<int>(a, cv::CC_STAT_AREA) > stats_.at<int>(b, cv::CC_STAT_AREA);
  });
  if (order_.size() > static_cast<std::size_t>(options_.max_candidates)) {
    order_.resize(static_cast<std::size_t>(options_.max_candidates));
  }
  for (int i : order_) {
    const int x = stats_.at<int>(i, cv::CC_STAT_LEFT);
    const int y = stats_.at<int>(i, cv::CC_STAT_TOP);
    const int w = stats_.at<int>(i, cv::CC_STAT_WIDTH);
    const int h = stats_.at<int>(i, cv::CC_STAT_HEIGHT);
    // A whole disc: the area-equivalent radius is unbiased (the bounding box is a pixel wider
    // than the disc); a clipped or occluded one: its extent is the better guess.
    const double area = stats_.at<int>(i, cv::CC_STAT_AREA);
    const double r_box = 0.5 * std::max(w, h);
    const double r_area = std::sqrt(area / CV_PI);
    const double r_small = r_area > 0.85 * r_box ? r_area : r_box;
    CircleCandidate c;
    // Shrunk-image coordinates first: the box's middle and the radius above.
    double cx = x + 0.5 * (w - 1), cy = y + 0.5 * (h - 1), r = r_small;
    double visible_share = 1;
    if (options_.place_clipped_discs &&
        ClippedDisc(x, y, w, h, mask_.size(), &cx, &cy, &r, &visible_share)) {
      c.fill_ratio = std::min(1.0, area / (visible_share * CV_PI * r * r));
    } else {
      c.fill_ratio = std::min(1.0, area / (CV_PI * r_box * r_box));
    }
    // Pixel u of the shrunk image covers full-resolution [s u - 0.5, s u + s - 0.5].
    c.circle.cx = roi.x + scale * cx + 0.5 * (scale - 1);
    c.circle.cy = roi.y + scale * cy + 0.5 * (scale - 1);
    c.circle.r = scale * r;
    c.colour_score = ColourScore(c.circle);
    out->push_back(c);
  }
  if (out->size() >= split_below) return;
  // Split discs beyond what the caller reads are dropped too: the search stops once split_
  // holds them (this signature's whole components are all in out already; a later
  // signature's only move the cut earlier).
  split_cap_ =
      std::min(static_cast<std::size_t>(options_.max_candidates), split_below - out->size());
  // Largest merged components first, as for the whole ones.
  std::sort(merged_.begin(), merged_.end(), [&](int a, int b) {
    return stats_.at<int>(a, cv::CC_STAT_AREA) > stats_.at<int>(b, cv::CC_STAT_AREA);
  });
  for (int i : merged_) {
    if (split_.size() >= split_cap_) break;
    DiscsInMergedComponent(i, roi, &split_);
  }
}

bool HsvDetector::SmearOf(int label, const cv::Rect& roi, CircleCandidate* smear) const {
  const int scale = options_.downscale;
  const int bx = stats_.at<int>(label, cv::CC_STAT_LEFT);
  const int by = stats_.at<int>(label, cv::CC_STAT_TOP);
  const int bw = stats_.at<int>(label, cv::CC_STAT_WIDTH);
  const int bh = stats_.at<int>(label, cv::CC_STAT_HEIGHT);
  const double area = stats_.at<int>(label, cv::CC_STAT_AREA);
  const double min_r = options_.min_radius_px / scale, max_r = options_.max_radius_px / scale;
  // A smear is at least a min_radius_px disc swept along kMinSmearElongation of its width.
  if (area < CV_PI * min_r * min_r || 0.5 * std::min(bw, bh) > max_r) return false;
  const int root = roots_[static_cast<std::size_t>(label - 1)];
  auto inside = [&](int x, int y) {
    const int l = labels_.ptr<int>(by + y)[bx + x];
    return l != 0 && parent_[static_cast<std::size_t>(l)] == root;
  };
  // The major axis from the second moments (Hu 1962), then the extents along both axes.
  double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0, mirrored = 0;
  for (int y = 0; y < bh; ++y) {
    for (int x = 0; x < bw; ++x) {
      if (!inside(x, y)) continue;
      n += 1;
      sx += x;
      sy += y;
      sxx += static_cast<double>(x) * x;
      syy += static_cast<double>(y) * y;
      sxy += static_cast<double>(x) * y;
      // Mirrored through the box centre: a capsule is point-symmetric, the lit crescent of a
      // shaded sphere or a corner of a surface is not.
      mirrored += inside(bw - 1 - x, bh - 1 - y);
    }
  }
  if (n < 1 || mirrored < Options::kMinSmearSymmetry * n) return false;
  const double mx = sx / n, my = sy / n;
  const double cxx = sxx / n - mx * mx, cyy = syy / n - my * my, cxy = sxy / n - mx * my;
  const double angle = 0.5 * std::atan2(2.0 * cxy, cxx - cyy);
  const double ux = std::cos(angle), uy = std::sin(angle);
  double along_min = 1e300, along_max = -1e300, across_min = 1e300, across_max = -1e300;
  for (int y = 0; y < bh; ++y) {
    for (int x = 0; x < bw; ++x) {
      if (!inside(x, y)) continue;
      const double along = (x - mx) * ux + (y - my) * uy;
      const double across = -(x - mx) * uy + (y - my) * ux;
      along_min = std::min(along_min, along);
      along_max = std::max(along_max, along);
      across_min = std::min(across_min, across);
      across_max = std::max(across_max, across);
    }
  }
  // Extents of pixel centres: the pixels' own width adds one.
  const double length = along_max - along_min + 1.0;
  const double half_width = 0.5 * (across_max - across_min + 1.0);
  const double elongation = length / (2.0 * half_width);
  if (half_width < min_r || half_width > max_r || elongation < Options::kMinSmearElongation ||
      elongation > Options::kMaxSmearElongation) {
    return false;
  }
  const double capsule_area =
      CV_PI * half_width * half_width + 2.0 * half_width * (length - 2.0 * half_width);
  const double fill = area / capsule_area;
  if (fill < options_.min_fill_ratio) return false;
  // A swept disc has round ends: its pixels lie within half_width of the swept segment. A
  // rectangle of the same extents (a panel's strip, a cuff of the marker's colour) fills the
  // capsule as well, but its square ends reach outside it: drawn strips 1.3-2x as long as wide
  // put 5-11 % of their pixels there, drawn capsules 0 % (HsvDetectorTest); a gray panel strip
  // of issue 4's full-frame scene was otherwise a smear in one frame of eight. Half a pixel of
  // slack for the anti-aliased, blurred outline.
  const double across_mid = 0.5 * (across_min + across_max);
  const double segment_lo = along_min + half_width - 0.5, segment_hi = along_max - half_width + 0.5;
  const double reach = half_width + 0.5;
  double outside = 0;
  for (int y = 0; y < bh; ++y) {
    for (int x = 0; x < bw; ++x) {
      if (!inside(x, y)) continue;
      const double along = (x - mx) * ux + (y - my) * uy;
      const double across = -(x - mx) * uy + (y - my) * ux - across_mid;
      const double beyond = along < segment_lo   ? segment_lo - along
                            : along > segment_hi ? along - segment_hi
                                                 : 0.0;
      outside += beyond * beyond + across * across > reach * reach;
    }
  }
  if (outside > Options::kMaxSmearCornerShare * n) return false;
  // The radius from the area of a capsule of this length, A = 2 a L - (4 - pi) a^2: the
  // extents across an oblique axis count the pixels' diagonals (up to 1.4 px per side).
  const double k = 4.0 - CV_PI;
  const double discriminant = length * length - k * area;
  const double radius = discriminant > 0 ? (length - std::sqrt(discriminant)) / k : half_width;
  // The middle of the oriented extents: the marker's position at mid-exposure.
  const double along_mid = 0.5 * (along_min + along_max);
  const double cx = mx + along_mid * ux - across_mid * uy;
  const double cy = my + along_mid * uy + across_mid * ux;
  // Pixel u of the shrunk image covers full-resolution [s u - 0.5, s u + s - 0.5].
  smear->circle.cx = roi.x + scale * (bx + cx) + 0.5 * (scale - 1);
  smear->circle.cy = roi.y + scale * (by + cy) + 0.5 * (scale - 1);
  smear->circle.r = scale * radius;
  smear->smear_length_px = scale * std::max(0.0, length - 2.0 * radius);
  smear->fill_ratio = std::min(1.0, fill);
  return true;
}

void HsvDetector::RecordMergedBox(int label, const cv::Rect& roi) {
  const int scale = options_.downscale;
  const cv::Rect box(roi.x + scale * stats_.at<int>(label, cv::CC_STAT_LEFT),
                     roi.y + scale * stats_.at<int>(label, cv::CC_STAT_TOP),
                     scale * stats_.at<int>(label, cv::CC_STAT_WIDTH),
                     scale * stats_.at<int>(label, cv::CC_STAT_HEIGHT));
  // Largest first; the smallest drops out when full (the capacity is reserved: no allocation).
  const auto at = static_cast<std::size_t>(
      std::find_if(merged_boxes_.begin(), merged_boxes_.end(),
                   [&](const cv::Rect& b) { return b.area() < box.area(); }) -
      merged_boxes_.begin());
  if (merged_boxes_.size() >= static_cast<std::size_t>(kMaxMergedBoxes)) {
    if (at >= merged_boxes_.size()) return;
    merged_boxes_.pop_back();
  }
  merged_boxes_.insert(merged_boxes_.begin() + static_cast<std::ptrdiff_t>(at), box);
}

// Erosion by a disc of radius e keeps exactly the points whose distance to the background is
// at least e: a disc of radius r >= e shrinks to a concentric disc of radius r - e, while a
// strip narrower than 2 e, or a speckled region whose gaps are closer than e, vanishes. The
// cores left are measured like whole components, with e added back to their radius.
void HsvDetector::DiscsInMergedComponent(int label, const cv::Rect& roi,
                                         std::vector<CircleCandidate>* out) {
  const double min_r = options_.min_radius_px / options_.downscale;
  const double erosion = std::max(1.0, options_.split_erosion_share * min_r);
  // Chamfer 3-4 distances (Borgefors 1986): 3 per axial step, 4 per diagonal one.
  const int root = roots_[static_cast<std::size_t>(label - 1)];
  const int bx = stats_.at<int>(label, cv::CC_STAT_LEFT);
  const int by = stats_.at<int>(label, cv::CC_STAT_TOP);
  const int bw = stats_.at<int>(label, cv::CC_STAT_WIDTH);
  const int bh = stats_.at<int>(label, cv::CC_STAT_HEIGHT);
  const cv::Size size(bw, bh);
  // With a border of zeros (background) around the box, so that the passes need no bounds
  // checks; distance_ is the box inside it.
  cv::Mat padded = internal::ScratchMat(&distance_storage_, cv::Size(bw + 2, bh + 2), CV_32S);
  std::fill(padded.ptr<int>(0), padded.ptr<int>(0) + bw + 2, 0);
  std::fill(padded.ptr<int>(bh + 1), padded.ptr<int>(bh + 1) + bw + 2, 0);
  for (int y = 1; y <= bh; ++y) {
    padded.ptr<int>(y)[0] = 0;
    padded.ptr<int>(y)[bw + 1] = 0;
  }
  distance_ = padded(cv::Rect(1, 1, bw, bh));
  // Forward pass; pixels outside the box and of other components are background.
  for (int y = 0; y < bh; ++y) {
    const int* l = labels_.ptr<int>(by + y) + bx;
    int* d = padded.ptr<int>(y + 1) + 1;
    const int* up = padded.ptr<int>(y) + 1;
    int last_label = 0;  // labels come in runs: one look-up of its set per run
    bool last_inside = false;
    for (int x = 0; x < bw; ++x) {
      if (l[x] != last_label) {
        last_label = l[x];
        last_inside = last_label != 0 && parent_[static_cast<std::size_t>(last_label)] == root;
      }
      if (!last_inside) {
        d[x] = 0;
        continue;
      }
      d[x] = std::min(std::min(d[x - 1], up[x]) + 3, std::min(up[x - 1], up[x + 1]) + 4);
    }
  }
  core_mask_ = internal::ScratchMat(&core_mask_storage_, size, CV_8U);
  int deepest = 0;  // chamfer distance of the component's innermost pixel
  for (int y = bh - 1; y >= 0; --y) {
    int* d = padded.ptr<int>(y + 1) + 1;
    const int* down = padded.ptr<int>(y + 2) + 1;
    for (int x = bw - 1; x >= 0; --x) {
      if (d[x] != 0) {
        const int v = std::min(d[x], std::min(std::min(d[x + 1], down[x]) + 3,
                                              std::min(down[x + 1], down[x - 1]) + 4));
        d[x] = v;
        deepest = std::max(deepest, v);
      }
    }
  }
  // Two markers overlapping in the image (one partly behind the other) join by a neck almost
  // as wide as the smaller one: an erosion that parts a thin surface strip leaves them one
  // core, too large or too ragged for a disc. Such a core is eroded deeper (each step
  // kDeeperErosion times the last) until its innermost pixel: each disc of it keeps a core at
  // every depth below its own radius, and a neck narrower than the smaller disc parts before
  // that disc's core vanishes. Cores that were discs, or were rejected for their colour
  // surroundings, are settled and not eroded further.
  constexpr double kDeeperErosion = 1.25;
  const std::size_t first_found = out->size();
  // Deeper erosion is for a few markers overlapping each other; a component larger than
  // kMaxOverlappingDiscs of the largest markers is a surface (a wall, a sleeve) whose marker,
  // if any, the first erosion already parts from it. Eroding such a surface step by step cost
  // the full-frame benchmark 4.3 -> 8.7 ms (its clutter components; labelling at every depth).
  constexpr double kMaxOverlappingDiscs = 4.0;
  const double max_r = options_.max_radius_px / options_.downscale;
  const bool surface =
      stats_.at<int>(label, cv::CC_STAT_AREA) > kMaxOverlappingDiscs * CV_PI * max_r * max_r;
  const double max_depth = surface ? std::min<double>(deepest, 3.0 * erosion + 1.0)
                                   : std::min<double>(deepest, 3.0 * max_r);
  for (double depth = erosion; 3.0 * depth < max_depth; depth *= kDeeperErosion) {
    const int threshold = static_cast<int>(std::lround(3.0 * depth));
    const bool first_depth = depth == erosion;  // the whole component is left to erode
    bool any = false;
    for (int y = 0; y < bh; ++y) {
      const int* d = distance_.ptr<int>(y);
      std::uint8_t* m = core_mask_.ptr<std::uint8_t>(y);
      for (int x = 0; x < bw; ++x) {
        m[x] = (first_depth || m[x] != 0) && d[x] >= threshold ? 255 : 0;
        any = any || m[x] != 0;
      }
    }
    if (!any || !CoresToDiscs(bx, by, depth, first_found, roi, out)) return;
    // Nothing left to erode (every core settled), or no deeper erosion to come: done.
    const bool deeper = 3.0 * depth * kDeeperErosion < max_depth;
    if (!deeper || std::none_of(unresolved_.begin(), unresolved_.end(),
                                [](std::uint8_t u) { return u != 0; })) {
      return;
    }
    // What is left to erode: the pixels of this depth's cores that were not disc-shaped.
    for (int y = 0; y < bh; ++y) {
      const int* l = core_labels_.ptr<int>(y);
      std::uint8_t* m = core_mask_.ptr<std::uint8_t>(y);
      for (int x = 0; x < bw; ++x) {
        m[x] = l[x] > 0 && unresolved_[static_cast<std::size_t>(
                               core_parent_[static_cast<std::size_t>(l[x])])] != 0
                   ? 255
                   : 0;
      }
    }
  }
}

bool HsvDetector::CoresToDiscs(int bx, int by, double erosion, std::size_t first_found,
                               const cv::Rect& roi, std::vector<CircleCandidate>* out) {
  constexpr double kRingInner = 1.25, kRingOuter = 1.6;
  const int scale = options_.downscale;
  const double min_r = options_.min_radius_px / scale;
  const double max_r = options_.max_radius_px / scale;
  core_labels_ = internal::ScratchMat(&core_labels_storage_, core_mask_.size(), CV_32S);
  const int n = ConnectedComponents(core_mask_, &core_labels_, &core_parent_, &core_label_stats_,
                                    &core_roots_, &core_stats_storage_, &core_stats_);
  // Indexed by a core's root label: its shape was no disc's (see DiscsInMergedComponent).
  // Sized like the label tables (to the bound ConnectedComponents reserved), so that a later
  // full-frame call does not allocate.
  internal::ReserveScratch(&unresolved_, core_parent_.capacity());
  unresolved_.assign(core_parent_.size(), 0);
  for (int i = 1; i < n; ++i) {
    std::uint8_t& unresolved = unresolved_[static_cast<std::size_t>(core_roots_[i - 1])];
    const int x = core_stats_.at<int>(i, cv::CC_STAT_LEFT);
    const int y = core_stats_.at<int>(i, cv::CC_STAT_TOP);
    const int w = core_stats_.at<int>(i, cv::CC_STAT_WIDTH);
    const int h = core_stats_.at<int>(i, cv::CC_STAT_HEIGHT);
    const double r_box = 0.5 * std::max(w, h);
    const double area = core_stats_.at<int>(i, cv::CC_STAT_AREA);
    // Area-equivalent radius of the core plus the erosion: the core's box would include the
    // stub left where the surface joined the disc.
    const double r = std::sqrt(area / CV_PI) + erosion;
    if (area < options_.min_fill_ratio * CV_PI * r_box * r_box || r > max_r) {
      unresolved = 1;
      continue;
    }
    if (r < min_r) continue;
    CircleCandidate c;
    c.circle.cx = roi.x + scale * (bx + x + 0.5 * (w - 1)) + 0.5 * (scale - 1);
    c.circle.cy = roi.y + scale * (by + y + 0.5 * (h - 1)) + 0.5 * (scale - 1);
    c.circle.r = scale * r;
    bool inside_kept = false;
    for (std::size_t k = first_found; k < out->size(); ++k) {
      const Circle& kept = (*out)[k].circle;
      inside_kept =
          inside_kept || std::hypot(c.circle.cx - kept.cx, c.circle.cy - kept.cy) < kept.r;
    }
    if (inside_kept) continue;
    // A marker is an object in front of the surface it touches: outside its rim the
    // signature holds on a small part of the ring only (where the sleeve or rim joins), while
    // a core eroded out of a larger surface of that colour (a table, a wall) is surrounded by
    // more of it.
    const double inner = ColourScore(Circle{c.circle.cx, c.circle.cy, kRingInner * c.circle.r});
    const double outer = ColourScore(Circle{c.circle.cx, c.circle.cy, kRingOuter * c.circle.r});
    const double ring_share = (outer * kRingOuter * kRingOuter - inner * kRingInner * kRingInner) /
                              (kRingOuter * kRingOuter - kRingInner * kRingInner);
    if (ring_share > options_.split_max_ring_share) continue;
    if (out->size() >= split_cap_) return false;
    c.fill_ratio = std::min(1.0, area / (CV_PI * r_box * r_box));
    c.colour_score = ColourScore(c.circle);
    out->push_back(c);
  }
  return true;
}

void HsvDetector::Reserve(const cv::Size& largest_roi) {
  const int s = options_.downscale;
  const cv::Size size(std::max(1, largest_roi.width / s), std::max(1, largest_roi.height / s));
  if (s > 1) internal::ScratchMat(&small_storage_, size, CV_8UC3);
  internal::ScratchMat(&hsv_storage_, size, CV_8UC3);
  for (cv::Mat* storage : {&raw_mask_storage_, &mask_storage_, &tmp_mask_storage_, &morph_storage_,
                           &sig_mask_storage_}) {
    internal::ScratchMat(storage, size, CV_8U);
  }
  internal::ScratchMat(&labels_storage_, size, CV_32S);
  // The component tables' bound, as ConnectedComponents reserves it.
  const std::size_t max_labels = static_cast<std::size_t>((size.width + 1) / 2) *
                                     static_cast<std::size_t>((size.height + 1) / 2) +
                                 1;
  internal::ReserveScratch(&parent_, max_labels);
  internal::ReserveScratch(&label_stats_, max_labels);
  internal::ReserveScratch(&roots_, max_labels);
  internal::ReserveScratch(&order_, max_labels);
  internal::ScratchMat(&stats_storage_, cv::Size(cv::CC_STAT_MAX, static_cast<int>(max_labels)),
                       CV_32S);
}

double HsvDetector::ColourScore(const Circle& circle) const {
  if (raw_mask_.empty() || circle.r <= 0) return 0.0;
  const int s = options_.downscale;
  // Disc in mask coordinates.
  const double cx = (circle.cx - roi_.x - 0.5 * (s - 1)) / s;
  const double cy = (circle.cy - roi_.y - 0.5 * (s - 1)) / s;
  const double r = circle.r / s;
  const int x0 = std::max(0, static_cast<int>(std::ceil(cx - r)));
  const int x1 = std::min(raw_mask_.cols - 1, static_cast<int>(std::floor(cx + r)));
  const int y0 = std::max(0, static_cast<int>(std::ceil(cy - r)));
  const int y1 = std::min(raw_mask_.rows - 1, static_cast<int>(std::floor(cy + r)));
  long inside = 0, hits = 0;
  for (int y = y0; y <= y1; ++y) {
    const auto* row = raw_mask_.ptr<std::uint8_t>(y);
    const double dy2 = (y - cy) * (y - cy);
    for (int x = x0; x <= x1; ++x) {
      if ((x - cx) * (x - cx) + dy2 > r * r) continue;
      ++inside;
      hits += row[x] != 0;
    }
  }
  return inside > 0 ? static_cast<double>(hits) / static_cast<double>(inside) : 0.0;
}

}  // namespace sphere
