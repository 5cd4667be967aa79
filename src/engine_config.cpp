#include "sphere/engine_config.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <type_traits>
#include <vector>

#include <opencv2/core.hpp>

namespace sphere {
namespace {

// Every field of Engine::Options, once, for both reading and writing: the visitor sees a
// dotted key, a pointer to the field, and for enums the parser of their spelling.
template <typename Visitor>
void VisitEngineOptions(Visitor& v, Engine::Options* o) {
  v.Field("engine.use_tracker", &o->use_tracker);
  v.Field("engine.max_markers", &o->max_markers);
  v.Field("engine.search_sigmas", &o->search_sigmas);
  v.Field("engine.search_radius_scale", &o->search_radius_scale);
  v.Field("engine.max_search_half_px", &o->max_search_half_px);
  v.Field("engine.max_coast_s", &o->max_coast_s);
  v.Field("engine.min_detection_score", &o->min_detection_score);
  v.Field("engine.max_radius_change", &o->max_radius_change);
  v.Field("engine.coast_drift_px_s", &o->coast_drift_px_s);
  v.Field("engine.appearance_tolerance", &o->appearance_tolerance);
  v.Field("engine.min_appearance_tolerance", &o->min_appearance_tolerance);
  v.Field("engine.min_position_sigma_px", &o->min_position_sigma_px);
  v.Field("engine.look_prior_sigma_radii", &o->look_prior_sigma_radii);
  v.Field("engine.blur_speed_px_per_frame", &o->blur_speed_px_per_frame);
  v.Field("engine.blur_max_edge_sigma_px", &o->blur_max_edge_sigma_px);
  v.Field("engine.turn_min_speed_px_per_frame", &o->turn_min_speed_px_per_frame);
  v.Field("engine.full_frame_search_interval", &o->full_frame_search_interval);
  v.Field("engine.min_separation_radii", &o->min_separation_radii);
  v.Field("engine.acquisition_tile_px", &o->acquisition_tile_px);
  v.Field("engine.acquisition_interval_s", &o->acquisition_interval_s);
  v.Field("engine.acquisition_contrast_ratio", &o->acquisition_contrast_ratio);
  v.Field("engine.acquisition_radius_log_sigma", &o->acquisition_radius_log_sigma);
  v.Field("engine.min_inside_fraction", &o->min_inside_fraction);
  v.Field("engine.reacquire_speed_px_s", &o->reacquire_speed_px_s);
  v.Field("engine.max_reacquire_distance_px", &o->max_reacquire_distance_px);
  v.Field("engine.min_reacquire_score", &o->min_reacquire_score);
  v.Field("engine.max_reacquire_radius_log_ratio", &o->max_reacquire_radius_log_ratio);

  MarkerDetector::Options& d = o->detection;
  v.Enum("detection.source", &d.source, DetectorSourceFromString);
  v.Field("detection.max_candidates", &d.max_candidates);
  v.Field("detection.min_score", &d.min_score);
  v.Field("detection.colour_weight", &d.colour_weight);
  v.Field("detection.edge_weight", &d.edge_weight);
  v.Field("detection.size_weight", &d.size_weight);
  v.Field("detection.distance_weight", &d.distance_weight);
  v.Field("detection.size_sigma_ratio", &d.size_sigma_ratio);
  v.Field("detection.residual_scale_px", &d.residual_scale_px);
  v.Field("detection.seed_from_prior", &d.seed_from_prior);
  v.Field("detection.full_frame_downscale", &d.full_frame_downscale);
  v.Field("detection.full_frame_min_pixels", &d.full_frame_min_pixels);
  v.Field("detection.merged_blob_hough", &d.merged_blob_hough);
  v.Field("detection.min_shading_snr", &d.min_shading_snr);
  v.Field("detection.max_refined", &d.max_refined);

  HsvDetector::Options& h = d.hsv;
  v.Field("detection.hsv.signature.hue_min", &h.signature.hue_min);
  v.Field("detection.hsv.signature.hue_max", &h.signature.hue_max);
  v.Field("detection.hsv.signature.sat_min", &h.signature.sat_min);
  v.Field("detection.hsv.signature.sat_max", &h.signature.sat_max);
  v.Field("detection.hsv.signature.val_min", &h.signature.val_min);
  v.Field("detection.hsv.signature.val_max", &h.signature.val_max);
  v.Field("detection.hsv.morphology_kernel_px", &h.morphology_kernel_px);
  v.Field("detection.hsv.min_radius_px", &h.min_radius_px);
  v.Field("detection.hsv.max_radius_px", &h.max_radius_px);
  v.Field("detection.hsv.min_fill_ratio", &h.min_fill_ratio);
  v.Field("detection.hsv.downscale", &h.downscale);
  v.Field("detection.hsv.max_candidates", &h.max_candidates);

  HoughDetector::Options& g = d.hough;
  v.Enum("detection.hough.method", &g.method, HoughMethodFromString);
  v.Field("detection.hough.dp", &g.dp);
  v.Field("detection.hough.min_dist_px", &g.min_dist_px);
  v.Field("detection.hough.canny_threshold", &g.canny_threshold);
  v.Field("detection.hough.accumulator_threshold", &g.accumulator_threshold);
  v.Field("detection.hough.alt_perfectness", &g.alt_perfectness);
  v.Field("detection.hough.min_radius_px", &g.min_radius_px);
  v.Field("detection.hough.max_radius_px", &g.max_radius_px);
  v.Field("detection.hough.blur_sigma_px", &g.blur_sigma_px);
  v.Field("detection.hough.downscale", &g.downscale);
  v.Field("detection.hough.max_candidates", &g.max_candidates);

  CircleRefiner::Options& r = d.refinement;
  v.Field("detection.refinement.radial_samples", &r.radial_samples);
  v.Field("detection.refinement.search_band", &r.search_band);
  v.Field("detection.refinement.sample_step_px", &r.sample_step_px);
  v.Field("detection.refinement.profile_half_width_px", &r.profile_half_width_px);
  v.Field("detection.refinement.psf_sigma_px", &r.psf_sigma_px);
  v.Field("detection.refinement.max_edge_sigma_px", &r.max_edge_sigma_px);
  v.Field("detection.refinement.min_edge_contrast", &r.min_edge_contrast);
  v.Field("detection.refinement.passes", &r.passes);
  v.Field("detection.refinement.max_iterations", &r.max_iterations);
  v.Field("detection.refinement.min_inlier_px", &r.min_inlier_px);
  v.Field("detection.refinement.min_edge_support", &r.min_edge_support);

  KalmanFilter::Options& k = o->filter;
  v.Field("filter.position_accel_psd", &k.position_accel_psd);
  v.Field("filter.radius_accel_psd", &k.radius_accel_psd);
  v.Field("filter.initial_velocity_sigma_px_s", &k.initial_velocity_sigma_px_s);
  v.Field("filter.initial_radius_velocity_sigma_px_s", &k.initial_radius_velocity_sigma_px_s);
  v.Field("filter.gate_probability", &k.gate_probability);
  v.Field("filter.max_accel_psd_scale", &k.max_accel_psd_scale);
  v.Field("filter.nis_fading_weight", &k.nis_fading_weight);
}

std::vector<std::string> Split(const std::string& dotted) {
  std::vector<std::string> parts;
  std::stringstream s(dotted);
  std::string part;
  while (std::getline(s, part, '.')) parts.push_back(part);
  return parts;
}

const char* TypeName(const cv::FileNode& n) {
  if (n.isInt()) return "an integer";
  if (n.isReal()) return "a number";
  if (n.isString()) return "a string";
  if (n.isMap()) return "a section";
  if (n.isSeq()) return "a list";
  return "empty";
}

class Reader {
 public:
  Reader(const cv::FileNode& root, std::string source) : root_(root), source_(std::move(source)) {}

  void Field(const char* key, double* value) {
    cv::FileNode n;
    if (!Find(key, &n)) return;
    if (!n.isInt() && !n.isReal()) Fail(key, n, "a number");
    const double x = n.isInt() ? static_cast<double>(static_cast<int>(n)) : static_cast<double>(n);
    if (!std::isfinite(x)) Fail(key, n, "a finite number");
    *value = x;
  }
  void Field(const char* key, int* value) {
    cv::FileNode n;
    if (!Find(key, &n)) return;
    if (!n.isInt()) Fail(key, n, "an integer");
    *value = static_cast<int>(n);
  }
  void Field(const char* key, bool* value) {
    cv::FileNode n;
    if (!Find(key, &n)) return;
    if (n.isInt() && (static_cast<int>(n) == 0 || static_cast<int>(n) == 1)) {
      *value = static_cast<int>(n) == 1;
      return;
    }
    if (n.isString()) {
      const std::string s = static_cast<std::string>(n);
      if (s == "true" || s == "false") {
        *value = s == "true";
        return;
      }
    }
    Fail(key, n, "true, false, 1 or 0");
  }
  template <typename E, typename Parse>
  void Enum(const char* key, E* value, Parse parse) {
    cv::FileNode n;
    if (!Find(key, &n)) return;
    if (!n.isString()) Fail(key, n, "a name");
    const auto parsed = parse(static_cast<std::string>(n));
    if (!parsed) {
      throw ConfigError(source_ + ": key '" + key + "' = '" + static_cast<std::string>(n) +
                        "' is not a known name; see the header of the component for the spellings");
    }
    *value = *parsed;
  }

  // Every key of the file must be one of the visited ones (or a section holding them).
  void CheckNoUnknownKeys() const { CheckSection(root_, ""); }

 private:
  bool Find(const char* key, cv::FileNode* out) {
    known_.insert(key);
    const std::vector<std::string> parts = Split(key);
    std::string prefix;
    for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
      prefix += (i ? "." : "") + parts[i];
      known_.insert(prefix);
    }
    cv::FileNode n = root_;
    for (const std::string& p : parts) {
      if (!n.isMap()) return false;
      n = n[p];
      if (n.empty() && n.type() == cv::FileNode::NONE) return false;
    }
    *out = n;
    return true;
  }
  [[noreturn]] void Fail(const char* key, const cv::FileNode& n, const char* expected) const {
    throw ConfigError(source_ + ": key '" + key + "' must be " + expected + ", not " + TypeName(n));
  }
  void CheckSection(const cv::FileNode& section, const std::string& prefix) const {
    for (auto it = section.begin(); it != section.end(); ++it) {
      const cv::FileNode child = *it;
      const std::string key = prefix.empty() ? child.name() : prefix + "." + child.name();
      if (known_.count(key) == 0) {
        std::string siblings;
        const std::size_t depth = prefix.empty() ? 0 : Split(prefix).size();
        for (const std::string& k : known_) {
          if (k.rfind(prefix.empty() ? "" : prefix + ".", 0) == 0 && Split(k).size() == depth + 1) {
            siblings += (siblings.empty() ? "" : ", ") + Split(k).back();
          }
        }
        throw ConfigError(source_ + ": unknown key '" + key + "'" +
                          (siblings.empty() ? "" : "; known keys here: " + siblings));
      }
      if (child.isMap()) CheckSection(child, key);
    }
  }

  cv::FileNode root_;
  std::string source_;
  std::set<std::string> known_;
};

// Writes nested sections in the order the fields are visited (fields of a section are
// contiguous in VisitEngineOptions).
class Writer {
 public:
  explicit Writer(cv::FileStorage* fs) : fs_(fs) {}
  ~Writer() { CloseTo(0); }

  void Field(const char* key, double* value) { Write(key, *value); }
  void Field(const char* key, int* value) { Write(key, *value); }
  void Field(const char* key, bool* value) { Write(key, std::string(*value ? "true" : "false")); }
  template <typename E, typename Parse>
  void Enum(const char* key, E* value, Parse) {
    Write(key, std::string(ToString(*value)));
  }

 private:
  template <typename T>
  void Write(const char* key, const T& value) {
    const std::vector<std::string> parts = Split(key);
    const std::vector<std::string> sections(parts.begin(), parts.end() - 1);
    std::size_t common = 0;
    while (common < open_.size() && common < sections.size() && open_[common] == sections[common])
      ++common;
    CloseTo(common);
    for (std::size_t i = common; i < sections.size(); ++i) {
      *fs_ << sections[i] << "{";
      open_.push_back(sections[i]);
    }
    *fs_ << parts.back() << value;
  }
  void CloseTo(std::size_t depth) {
    while (open_.size() > depth) {
      *fs_ << "}";
      open_.pop_back();
    }
  }
  cv::FileStorage* fs_;
  std::vector<std::string> open_;
};

Engine::Options ParseStorage(cv::FileStorage& fs, const std::string& source_name) {
  Engine::Options options;
  const cv::FileNode root = fs.root();
  if (!root.isMap()) {
    throw ConfigError(source_name +
                      ": the config must be a map of sections (engine, detection, "
                      "tracking, filter)");
  }
  Reader reader(root, source_name);
  VisitEngineOptions(reader, &options);
  reader.CheckNoUnknownKeys();
  try {
    options.Validate();
  } catch (const std::invalid_argument& e) {
    throw ConfigError(source_name + ": " + e.what());
  }
  return options;
}

// "line N: what" from a cv::FileStorage parse error. OpenCV 4.6 passes its parser's message as
// the exception's function name and the function name as its description (err = "parseValue",
// func = "<name>(N): Missing , between the elements"), and in memory mode <name> is the whole
// buffer; so the message is looked for in both fields, after the last "(N): ".
std::string DescribeParseError(const cv::Exception& e) {
  for (const std::string* field : {&e.func, &e.err}) {
    const std::size_t close = field->rfind("): ");
    if (close == std::string::npos) continue;
    const std::size_t open = field->rfind('(', close);
    if (open == std::string::npos || open + 1 >= close) continue;
    const std::string line = field->substr(open + 1, close - open - 1);
    if (line.find_first_not_of("0123456789") != std::string::npos) continue;
    return "line " + line + ": " + field->substr(close + 3);
  }
  return e.err;
}

bool IsKeyChar(char c, bool first) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '_' ||
         (!first && c >= '0' && c <= '9');
}

// OpenCV 4.6's YAML parser loops for ever on some malformed text (five such inputs were found by
// config_fuzzer, each a line that is no "key: value"); the loop is inside cv::FileStorage. So a
// YAML config is first checked against the shape every config has: printable ASCII, and lines
// that are blank, comments, the %YAML header, a document marker, "key: value" or "- item".
// Throws ConfigError naming the first line that is not.
void CheckYamlShape(const std::string& text, const std::string& source_name) {
  std::size_t line_begin = 0;
  for (int line = 1; line_begin <= text.size(); ++line) {
    std::size_t line_end = text.find('\n', line_begin);
    if (line_end == std::string::npos) line_end = text.size();
    std::string content = text.substr(line_begin, line_end - line_begin);
    line_begin = line_end + 1;
    if (!content.empty() && content.back() == '\r') content.pop_back();
    const auto fail = [&](const std::string& why) {
      throw ConfigError(source_name + ": syntax error at line " + std::to_string(line) + ": " +
                        why +
                        "; expected YAML (first line %YAML:1.0, then 'key: value' lines) or "
                        "JSON ({ ... })");
    };
    for (const char c : content) {
      if (c == '\t') fail("a tab character (configs use spaces)");
      if (c < 0x20 || c > 0x7e) fail("a byte that is not printable ASCII");
    }
    // A comment starts at a '#' at the line start or after a space (config values hold none).
    for (std::size_t hash = content.find('#'); hash != std::string::npos;
         hash = content.find('#', hash + 1)) {
      if (hash == 0 || content[hash - 1] == ' ') {
        content.resize(hash);
        break;
      }
    }
    const std::size_t first = content.find_first_not_of(' ');
    if (first == std::string::npos) continue;
    const std::size_t last = content.find_last_not_of(' ');
    std::string body = content.substr(first, last - first + 1);
    if (body == "---" || body == "...") continue;
    if (body.rfind("%YAML", 0) == 0 && first == 0) continue;
    while (body.rfind("- ", 0) == 0) body.erase(0, 2);  // sequence items
    if (body == "-") continue;
    std::size_t key_end = 0;
    while (key_end < body.size() && IsKeyChar(body[key_end], key_end == 0)) ++key_end;
    const bool key_value = key_end > 0 && key_end < body.size() && body[key_end] == ':' &&
                           (key_end + 1 == body.size() || body[key_end + 1] == ' ');
    const bool was_item = content.find("- ", first) == first;
    if (!key_value && !was_item) fail("'" + body + "' is a line without a key");
  }
}

}  // namespace

Engine::Options ParseEngineConfig(const std::string& text, const std::string& source_name) {
  // Found by config_fuzzer: OpenCV 4.6's YAML parser loops forever when a "---" is followed on
  // its line by one character and "YAML:" (e.g. "%YAML:1.0\n---%YAML:1.0\n\nen---\neng", or
  // with \x7f for the %). A config is one document with one directive, so "YAML:" anywhere but
  // in the first %YAML:1.0 is refused before the parser sees it.
  const std::size_t first_directive = text.find("%YAML:");
  const std::size_t second_directive =
      text.find("YAML:", first_directive == std::string::npos ? 0 : first_directive + 6);
  if (second_directive != std::string::npos) {
    const auto line = 1 + std::count(text.begin(), text.begin() + second_directive, '\n');
    throw ConfigError(source_name + ": line " + std::to_string(line) +
                      ": a second YAML directive; a config holds one document, with %YAML:1.0 "
                      "on its first line only");
  }
  // Found by config_fuzzer too: the same loop with "---\x7fY:AML:1.0", and another with
  // "d---\t" in mid-line. What the hangs share is a "---" that is not a document marker alone on
  // its line; no config value contains one, so outside comments it must stand alone.
  for (std::size_t at = text.find("---"); at != std::string::npos; at = text.find("---", at + 3)) {
    const std::size_t line_begin = at == 0 ? 0 : text.rfind('\n', at - 1) + 1;
    const std::size_t line_end = std::min(text.find('\n', at), text.size());
    if (text.find('#', line_begin) < at) continue;  // in a comment
    const std::size_t rest = text.find_first_not_of(" \t\r", at + 3);
    const bool alone = at == line_begin && (rest == std::string::npos || rest >= line_end);
    if (!alone) {
      const auto line = 1 + std::count(text.begin(), text.begin() + at, '\n');
      throw ConfigError(source_name + ": line " + std::to_string(line) +
                        ": '---' may only stand alone on its line, as the document marker");
    }
  }
  const std::size_t first_char = text.find_first_not_of(" \t\r\n");
  if (first_char == std::string::npos || text[first_char] != '{') CheckYamlShape(text, source_name);
  cv::FileStorage fs;
  try {
    if (!fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY)) {
      throw ConfigError(source_name + ": not a YAML or JSON config");
    }
  } catch (const cv::Exception& e) {
    throw ConfigError(source_name + ": syntax error at " + DescribeParseError(e) +
                      "; expected YAML (first line %YAML:1.0) or JSON ({ ... })");
  } catch (const std::exception& e) {
    // Found by config_fuzzer: on some malformed YAML (a key-less "  :" line among mapping
    // entries) OpenCV's parser lets a std::length_error out instead of a parse error.
    throw ConfigError(source_name + ": syntax error: the YAML/JSON parser gave up (" + e.what() +
                      "); check for a line without a key or an unclosed bracket");
  }
  try {
    return ParseStorage(fs, source_name);
  } catch (const cv::Exception& e) {
    throw ConfigError(source_name + ": cannot read the config: " + e.what());
  }
}

Engine::Options LoadEngineConfig(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) {
    throw ConfigError("config " + path + " cannot be opened: check the path and its permissions");
  }
  std::stringstream text;
  text << file.rdbuf();
  std::string content = text.str();
  if (content.find_first_not_of(" \t\r\n") == std::string::npos) {
    throw ConfigError("config " + path + " is empty");
  }
  // cv::FileStorage recognises YAML by its directive and JSON by its brace.
  const std::size_t first = content.find_first_not_of(" \t\r\n");
  if (content[first] != '{' && content.rfind("%YAML", first) != first) {
    content = "%YAML:1.0\n" + content;
  }
  return ParseEngineConfig(content, path);
}

std::string EngineConfigToYaml(const Engine::Options& options) {
  cv::FileStorage fs(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  {
    Writer writer(&fs);
    Engine::Options copy = options;
    VisitEngineOptions(writer, &copy);
  }
  return fs.releaseAndGetString();
}

void SaveEngineConfig(const std::string& path, const Engine::Options& options) {
  const std::string text = EngineConfigToYaml(options);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::trunc);
    if (!f || !(f << text) || !f.flush()) {
      throw std::runtime_error("cannot write config " + path +
                               ": check the folder exists and is writable");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    throw std::runtime_error("cannot write config " + path + " (rename from " + tmp + " failed)");
  }
}

}  // namespace sphere
