#include "clients/cli/chapter_report_common.h"

#include <filesystem>
#include <set>
#include <system_error>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::cli {
namespace {

std::string MarkdownCell(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '|') out += '\\';
    out += c == '\n' ? ' ' : c;
  }
  return out;
}

}  // namespace

std::optional<double> LatestRun::Get(const std::string& key) const {
  auto it = latest.find(key);
  if (it == latest.end()) return std::nullopt;
  return it->second;
}

absl::StatusOr<std::vector<LatestRun>> LoadNewestFinishedRuns(services::MetricsReader& reader,
                                                              const RunPredicate& relevant) {
  store::RunFilter filter;
  filter.status = store::RunStatus::kFinished;
  COSAFE_ASSIGN_OR_RETURN(std::vector<store::RunRecord> runs, reader.ListRuns(filter));
  std::vector<LatestRun> out;
  std::set<std::pair<std::string, uint64_t>> seen;
  for (store::RunRecord& run : runs) {  // newest first
    if (run.status != store::RunStatus::kFinished) continue;
    COSAFE_ASSIGN_OR_RETURN(const bool wanted, relevant(run));
    if (!wanted) continue;
    if (!seen.insert({run.experiment_name, run.seed}).second) continue;  // an older run
    LatestRun data;
    COSAFE_ASSIGN_OR_RETURN(std::vector<store::MetricSeries> series,
                            reader.QueryRunMetrics(run.run_id));
    for (const store::MetricSeries& s : series) {
      if (s.size() > 0) data.latest[s.key] = s.values.back();
    }
    data.run = std::move(run);
    out.push_back(std::move(data));
  }
  return out;
}

std::optional<std::string> ExperimentSuffix(const std::string& name, absl::string_view stem) {
  if (!absl::StartsWith(name, stem)) return std::nullopt;
  std::string rest = name.substr(stem.size());
  if (!rest.empty() && rest[0] != '_') return std::nullopt;
  return rest;
}

std::optional<metrics::MeanStd> SeedSummary(const std::vector<double>& values) {
  if (values.empty()) return std::nullopt;
  absl::StatusOr<metrics::MeanStd> s = metrics::MeanAndStd(values);
  if (!s.ok()) return std::nullopt;
  return *s;
}

std::string MeanStdCell(const std::optional<metrics::MeanStd>& s, int digits) {
  return s.has_value() ? metrics::FormatMeanStd(*s, digits) : kNoData;
}

std::string MarkdownTable(const std::vector<std::string>& header, const std::vector<bool>& right,
                          const std::vector<std::vector<std::string>>& rows) {
  std::string out = "|";
  for (const std::string& h : header) absl::StrAppend(&out, " ", MarkdownCell(h), " |");
  out += "\n|";
  for (size_t c = 0; c < header.size(); ++c) {
    out += c < right.size() && right[c] ? "---:|" : "---|";
  }
  out += "\n";
  for (const std::vector<std::string>& row : rows) {
    out += "|";
    for (size_t c = 0; c < header.size(); ++c) {
      absl::StrAppend(&out, " ", c < row.size() ? MarkdownCell(row[c]) : "", " |");
    }
    out += "\n";
  }
  return out;
}

absl::Status CreateReportDirectory(const std::string& out_dir) {
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("cannot create report directory '", out_dir, "': ", ec.message()));
  }
  return absl::OkStatus();
}

void SectionOutput::Heading(const std::string& text) {
  html.BeginSection(text);
  const bool blank = markdown.empty() || absl::EndsWith(markdown, "\n\n");
  absl::StrAppend(&markdown, blank ? "" : "\n", "## ", text, "\n\n");
}

void SectionOutput::SubHeading(const std::string& text) {
  html.AddParagraph(text);
  absl::StrAppend(&markdown, "### ", text, "\n\n");
}

void SectionOutput::Note(const std::string& text) {
  html.AddNote(text);
  absl::StrAppend(&markdown, text, "\n\n");
}

void SectionOutput::Paragraph(const std::string& text) {
  html.AddParagraph(text);
  absl::StrAppend(&markdown, text, "\n\n");
}

void SectionOutput::AddTable(std::string caption, std::vector<std::string> header,
                             std::vector<bool> right, std::vector<std::vector<std::string>> rows) {
  absl::StrAppend(&markdown, MarkdownTable(header, right, rows), "\n");
  report::Table t;
  t.caption = std::move(caption);
  t.columns = std::move(header);
  t.rows = std::move(rows);
  html.AddTable(std::move(t));
}

void SectionOutput::AddTable(std::string caption, std::vector<std::string> header,
                             std::vector<std::vector<std::string>> rows) {
  std::vector<bool> right(header.size(), true);
  if (!right.empty()) right[0] = false;
  AddTable(std::move(caption), std::move(header), std::move(right), std::move(rows));
}

}  // namespace cosafe::cli
