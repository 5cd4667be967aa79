// Zero-mean normalised cross-correlation of a template at every shift inside an image (what
// cv::matchTemplate computes with TM_CCOEFF_NORMED), on grow-only member scratch, so that a
// call per frame allocates nothing once the largest image and template were seen.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace sphere::internal {

class NccMatcher {
 public:
  // Sets `*scores` to the (image.cols - templ.cols + 1) x (image.rows - templ.rows + 1) CV_32F
  // map of correlations in [-1, 1]: score(x, y) compares `templ` with the image window whose
  // top-left pixel is (x, y). Both images CV_8UC1 (views allowed), templ no larger than image.
  // A flat window scores 0 and a flat template 1 everywhere (as OpenCV). `*scores` is a view
  // into this matcher's storage, valid until the next call.
  void Match(const cv::Mat& image, const cv::Mat& templ, cv::Mat* scores);

  // Sizes the scratch for images and templates up to these sizes, so that no later Match
  // within them allocates.
  void Reserve(const cv::Size& largest_image, const cv::Size& largest_templ);

 private:
  cv::Mat scores_storage_;         // see internal::ScratchMat
  std::vector<float> image_;       // the image as floats, row-major
  std::vector<float> weights_;     // the template minus its mean
  std::vector<double> sums_;       // (cols + 1) x (rows + 1) integral image of the pixels
  std::vector<double> squares_;    // and of their squares
  std::vector<float> row_sums_;    // one template row's correlation at every x of a score row
  std::vector<double> numerator_;  // the whole template's, one score row
};

}  // namespace sphere::internal
