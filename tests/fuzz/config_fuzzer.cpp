// Fuzzes the engine config loader: any text must parse to Options that validate, or throw
// ConfigError, never crash, hang or throw anything else (a cv::Exception escaping from the YAML
// or JSON parser would reach the user as an internal error instead of "FILE: key ... must be").
// What parses must also survive the writer: EngineConfigToYaml's text parses back to the same
// YAML, so a config sphere_calibrate saves is always one sphere_tracker can read.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "sphere/engine_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  sphere::Engine::Options options;
  try {
    options = sphere::ParseEngineConfig(text, "fuzz-config");
  } catch (const sphere::ConfigError&) {
    return 0;
  }
  options.Validate();  // ParseEngineConfig promised valid options: a throw here is a bug
  const std::string yaml = sphere::EngineConfigToYaml(options);
  sphere::Engine::Options reread;
  try {
    reread = sphere::ParseEngineConfig(yaml, "fuzz-config-rewritten");
  } catch (const sphere::ConfigError& e) {
    std::fprintf(stderr, "written config does not parse back: %s\n%s\n", e.what(), yaml.c_str());
    std::abort();
  }
  if (sphere::EngineConfigToYaml(reread) != yaml) {
    std::fprintf(stderr, "written config changes when read back:\n%s\n", yaml.c_str());
    std::abort();
  }
  return 0;
}
