// The engine's config file: every field of Engine::Options, nested as the structs are, in YAML
// or JSON through cv::FileStorage. sphere_calibrate writes it; sphere_tracker --config reads it.
//
//   %YAML:1.0
//   ---
//   engine:
//     max_markers: 6
//     max_coast_s: 0.25
//   detection:
//     source: both
//     hsv:
//       signature: { hue_min: 0, hue_max: 179, sat_min: 0, sat_max: 60, val_min: 60, val_max: 255 }
//   filter:
//     position_accel_psd: 4.0e6
//
// Keys left out keep their defaults. An unknown key, a value of the wrong type or out of range
// is an error naming the file, the key and the rule.
#pragma once

#include <stdexcept>
#include <string>

#include "sphere/engine.hpp"

namespace sphere {

class ConfigError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Reads a YAML (.yaml/.yml) or JSON (.json) config. Throws ConfigError (missing or unreadable
// file, syntax error, unknown key, wrong type, value out of range).
Engine::Options LoadEngineConfig(const std::string& path);
// The same from text; `source_name` is used in messages. `format` is "yaml" or "json".
Engine::Options ParseEngineConfig(const std::string& text, const std::string& source_name);

// Writes every field (so the file documents the defaults too). Throws std::runtime_error naming
// the path when it cannot be written.
void SaveEngineConfig(const std::string& path, const Engine::Options& options);
// The YAML text SaveEngineConfig writes.
std::string EngineConfigToYaml(const Engine::Options& options);

}  // namespace sphere
