// Experiment files: YAML documents mapped onto cosafe.experiment.v1.ExperimentSpec
// (proto/cosafe/experiment/v1/experiment.proto).
//
// Mapping (generic, by protobuf reflection, so every field of the spec is
// supported without a hand-written table):
//   * keys are the proto field names (snake_case); a YAML mapping fills a
//     message, a YAML sequence a repeated field, a mapping a proto map;
//   * numbers: plain scalars; integers also as `1e6` or `1_000_000` when the
//     value is integral; doubles also `.inf`/`.nan` (rejected later by
//     validation); quoted strings are not numbers;
//   * booleans: true/false, yes/no, on/off (any case);
//   * enums by value name, any case, with or without the enum prefix
//     (`kind: sac` = `kind: ALGORITHM_KIND_SAC`);
//   * a message key with no value (`random:` or `random: {}`) sets the
//     message with its defaults (it selects a oneof member).
// Rejected, before anything runs, with InvalidArgument naming the origin
// (`file:line:column`, 1-based, from yaml-cpp's marks), the full key path
// and the problem: malformed YAML (yaml-cpp's own message and position),
// more than one document, unknown keys (with a "did you mean" suggestion),
// duplicate keys, two members of one oneof, wrong types, integers out of
// their type's range, and (after loading) every semantic rule of
// spec_validate.h, whose paths are mapped back to the key's line.
// yaml-cpp exceptions never escape this interface.
//
// Overrides (`cosafe run F --set key=value`): ApplyOverride sets one field by
// its dotted path (`algorithm.sac.learning_rate`, `budget.stages[1].total_steps`,
// `variants[quick].description` for map entries); the value is parsed as a
// YAML value with the same rules, so lists and messages can be given
// (`seeds=[1,2,3]`, `environment.dubins_car={}`). An override replaces the
// whole field it names; setting a member of a oneof selects it (replacing the
// previously chosen member).
#pragma once

#include <cstddef>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {


// Where a value of the spec came from: a file position (line/column 1-based)
// or an override (`--set k=v`, line 0).
struct SourceLocation {
  std::string origin;  // the file name or "--set key=value"
  int line = 0;        // 1-based; 0 when not from a file
  int column = 0;      // 1-based; 0 when not from a file
  // "file:12:5" or the origin alone.
  std::string ToString() const;
};

// Key path ("environment.double_integrator.dt", "budget.stages[0].name")
// -> where it was set.
class SpecSourceMap {
 public:
  void Record(const std::string& path, SourceLocation location);
  // Forgets `path` and everything below it (it was replaced).
  void EraseSubtree(absl::string_view path);
  // The location of `path` or of its nearest recorded ancestor; nullptr if
  // none is recorded.
  const SourceLocation* Find(absl::string_view path) const;
  size_t size() const { return locations_.size(); }
  // The file the map was loaded from ("" when none).
  const std::string& file() const { return file_; }
  void set_file(std::string file) { file_ = std::move(file); }

 private:
  std::map<std::string, SourceLocation, std::less<>> locations_;
  std::string file_;
};

struct LoadedSpec {
  v1::ExperimentSpec spec;
  SpecSourceMap sources;
};

struct LoadOptions {
  std::string variant;                 // apply ExperimentSpec.variants[variant] first; "" = none
  std::vector<std::string> overrides;  // "key=value", applied in order after the variant
  bool validate = true;                // run ValidateSpec (spec_validate.h) at the end
};

// Files larger than this are rejected (an experiment file is a few KiB).
inline constexpr size_t kMaxSpecBytes = 1 << 20;

// Parses `yaml` (named `filename` in messages), applies the variant and the
// overrides, and validates. InvalidArgument as described above.
absl::StatusOr<LoadedSpec> ParseSpecYaml(absl::string_view yaml, absl::string_view filename,
                                         const LoadOptions& options = {});
// Reads `path` (NotFound / InvalidArgument for unreadable or oversized
// files), then as ParseSpecYaml with the path as the file name.
absl::StatusOr<LoadedSpec> LoadSpecFile(const std::string& path, const LoadOptions& options = {});

// Splits "key=value" at the first '='; InvalidArgument when there is no '='
// or the key is empty.
absl::StatusOr<std::pair<std::string, std::string>> ParseOverride(absl::string_view assignment);

// Sets the field at `key` from the YAML text `value`. InvalidArgument
// "--set key=value: path: problem" for an unknown path, a bad index or a
// value of the wrong type; `spec` is unchanged on error. Records the
// override in `sources` when given. Does not validate ranges (ValidateSpec).
absl::Status ApplyOverride(v1::ExperimentSpec* spec, absl::string_view key,
                           absl::string_view value, SpecSourceMap* sources = nullptr);

// Applies spec.variants[name] (NotFound naming the known variants when absent).
absl::Status ApplyVariant(v1::ExperimentSpec* spec, absl::string_view name,
                          SpecSourceMap* sources = nullptr);

// ValidateSpec with each issue prefixed by the location of its key
// ("file:12:5: environment.double_integrator.dt: must be > 0").
absl::Status ValidateLoadedSpec(const LoadedSpec& loaded);

}  // namespace cosafe::experiment
