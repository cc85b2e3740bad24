// What `cosafe report --chapter 2` (chapter2_report.cc) and `--chapter 3`
// (chapter3_report.cc) share, kept in one place so that both chapters select
// runs and write their tables the same way: the run selection (per
// experiment and seed the newest FINISHED run, a metric's value its latest
// point), experiment-name suffixes ("_quick"), mean ± sample std cells over
// seeds, the GitHub markdown table and the section writer that puts every
// heading, note, paragraph and table into both the markdown file and the
// HTML page. Internal to the two reports: their public headers do not
// include it.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/metrics/statistics.h"
#include "libs/report/html.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::cli {

// A table cell for runs without the metric.
inline constexpr const char* kNoData = "no data";

// One run with its latest metric values (key -> value at the highest step).
struct LatestRun {
  store::RunRecord run;
  std::map<std::string, double> latest;

  std::optional<double> Get(const std::string& key) const;
  bool Has(const std::string& key) const { return latest.count(key) > 0; }
};

// Whether a finished run takes part in a report; may read the store (its
// tags), so errors pass through.
using RunPredicate = std::function<absl::StatusOr<bool>(const store::RunRecord&)>;

// Per (experiment_name, seed) the newest FINISHED run of the store for which
// `relevant` holds, with its latest metric values; newest first (ListRuns's
// order). Older runs of an experiment and seed, and failed, cancelled and
// running runs, are left out. Store errors pass through.
absl::StatusOr<std::vector<LatestRun>> LoadNewestFinishedRuns(services::MetricsReader& reader,
                                                              const RunPredicate& relevant);

// The suffix after `stem` in the experiment name `name` when it is empty or
// starts with '_' ("_quick"); nullopt when `name` is not `stem` + suffix.
std::optional<std::string> ExperimentSuffix(const std::string& name, absl::string_view stem);

// Mean ± sample std of `values` (metrics::MeanAndStd); nullopt for none.
std::optional<metrics::MeanStd> SeedSummary(const std::vector<double>& values);

// "46.38 ± 20.37" with `digits` decimals; kNoData for nullopt.
std::string MeanStdCell(const std::optional<metrics::MeanStd>& s, int digits);

// A GitHub markdown table; `right` marks right-aligned columns (missing
// entries: left). '|' in a cell is escaped, a newline becomes a space; a row
// shorter than the header gets empty cells.
std::string MarkdownTable(const std::vector<std::string>& header, const std::vector<bool>& right,
                          const std::vector<std::vector<std::string>>& rows);

// Creates the report directory `out_dir` (and its parents); Internal naming
// it when that fails.
absl::Status CreateReportDirectory(const std::string& out_dir);

// Both outputs of a section: the markdown file and the HTML page's blocks.
struct SectionOutput {
  report::ReportBuilder& html;
  std::string& markdown;

  // "## text", after a blank line unless the markdown is empty or already
  // ends with one; a new section of the page.
  void Heading(const std::string& text);
  void SubHeading(const std::string& text);  // "### text"; a paragraph of the page
  void Note(const std::string& text);
  void Paragraph(const std::string& text);
  // The markdown table (then a blank line) and the page's table.
  void AddTable(std::string caption, std::vector<std::string> header, std::vector<bool> right,
                std::vector<std::vector<std::string>> rows);
  // The same with the first column left-aligned and the others right-aligned.
  void AddTable(std::string caption, std::vector<std::string> header,
                std::vector<std::vector<std::string>> rows);
};

}  // namespace cosafe::cli
