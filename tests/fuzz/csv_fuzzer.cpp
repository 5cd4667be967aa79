// Fuzzes the CSV parsers: any input must parse or throw CsvError, never crash, hang or throw
// anything else. The input is split at its first NUL byte into a ground-truth text and a
// trajectory text; when both parse, they are scored, which fuzzes the metrics too.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "sphere/metrics.hpp"
#include "sphere/trajectory_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  const std::size_t split = input.find('\0');
  const std::string_view truth_text = input.substr(0, split);
  const std::string_view output_text =
      split == std::string_view::npos ? input : input.substr(split + 1);

  std::vector<sphere::GroundTruthRow> truth;
  std::vector<sphere::TrajectoryRow> output;
  bool truth_ok = false;
  bool output_ok = false;
  try {
    truth = sphere::ParseGroundTruthCsv(truth_text, "fuzz-gt");
    truth_ok = true;
  } catch (const sphere::CsvError&) {
  }
  try {
    output = sphere::ParseTrajectoryCsv(output_text, "fuzz-trajectory");
    output_ok = true;
  } catch (const sphere::CsvError&) {
  }
  if (truth_ok && output_ok) {
    const sphere::SequenceMetrics metrics = sphere::Evaluate(truth, output);
    (void)sphere::ToJson({metrics});
    (void)sphere::FormatTable({metrics});
  }
  return 0;
}
