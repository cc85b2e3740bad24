// `cosafe report --chapter 2` (clients/cli/chapter2_report.{h,cc}) and the
// co-safe section of `cosafe report RUN` on a temp-file store filled the way
// services/learner/co_safe_run.cc fills it: per experiment the seed means of
// the stored totals (newest FINISHED run per seed; older, failed runs and
// superseded points ignored), the measured change next to the thesis's
// figures (2 and 4 agents; "beyond the thesis" otherwise), quick runs apart
// from full ones, figures rebuilt from stored trajectories (compared with
// the renderer's output on the same hand-made paths), one-line notes for
// experiments without runs, and the CLI flag through the built binary.
#include "clients/cli/chapter2_report.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "clients/cli/report_command.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/co_safe_approx.h"
#include "libs/report/co_safe_figures.h"
#include "libs/report/html.h"
#include "libs/report/svg.h"
#include "libs/store/metrics_store.h"
#include "tests/clients/cli/chapter_report_test_util.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::cli {
namespace {

using report::testing::CheckMarkup;
using report::testing::ReadFile;
using store::RunStatus;
using ::testing::HasSubstr;
using testing::MeanStdText;
using testing::Metrics;
using ::testing::Not;
using testing::Row;
#ifdef COSAFE_CLI_BINARY
using testing::RunCli;
#endif

using Path = std::vector<Eigen::Vector2d>;

constexpr const char* kMinus = "\xE2\x88\x92";

double Mean(const std::vector<double>& v) {
  double sum = 0.0;
  for (double x : v) sum += x;
  return sum / static_cast<double>(v.size());
}

// The change of the means, "−61.2 %" for a 61.2 % reduction.
std::string ChangeOfMeans(const std::vector<double>& baseline, const std::vector<double>& co_safe) {
  const double b = Mean(baseline), c = Mean(co_safe);
  const double change = 100.0 * (c - b) / b;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.1f %%", std::fabs(change));
  return absl::StrCat(change < 0 ? kMinus : "+", buf);
}

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// The markdown between the "### <experiment>:" heading and the next heading.
std::string Subsection(const std::string& md, const std::string& experiment) {
  const std::string start = absl::StrCat("### ", experiment, ":");
  const size_t at = md.find(start);
  if (at == std::string::npos) return "";
  size_t end = md.find("\n#", at + start.size());
  return md.substr(at, end == std::string::npos ? std::string::npos : end - at);
}

// One variant's stored scalars, per agent values `dtw`/`toc` (totals are
// their sums), as services/learner/co_safe_run.cc names them.
void AddVariant(Metrics* m, const std::string& v, const std::vector<double>& dtw,
                const std::vector<double>& toc, double success, double collisions,
                double min_separation) {
  const std::string p = absl::StrCat("cosafe/", v, "/");
  double total_dtw = 0, total_toc = 0;
  for (size_t i = 0; i < dtw.size(); ++i) {
    (*m)[absl::StrCat(p, "agent/", i, "/dtw")] = dtw[i];
    (*m)[absl::StrCat(p, "agent/", i, "/toc_s")] = toc[i];
    total_dtw += dtw[i];
    total_toc += toc[i];
  }
  (*m)[p + "total_dtw_mean"] = total_dtw;
  (*m)[p + "total_dtw_std"] = 0.25 * total_dtw;
  (*m)[p + "total_toc_s_mean"] = total_toc;
  (*m)[p + "total_toc_s_std"] = 0.1 * total_toc;
  (*m)[p + "success_rate"] = success;
  (*m)[p + "collision_events"] = collisions;
  (*m)[p + "min_separation"] = min_separation;
  (*m)[p + "min_margin"] = min_separation - 3.0;
  (*m)[p + "min_margin_both"] = min_separation - 2.0;
  (*m)[p + "trials"] = 20;
}

struct Variant {
  std::vector<double> dtw, toc;
  double success = 1.0, collisions = 0.0, min_separation = 2.5;
};

Metrics CoSafeMetrics(const Variant& baseline, const Variant& co_safe, double train_seconds) {
  Metrics m;
  AddVariant(&m, "baseline", baseline.dtw, baseline.toc, baseline.success, baseline.collisions,
             baseline.min_separation);
  AddVariant(&m, "co_safe", co_safe.dtw, co_safe.toc, co_safe.success, co_safe.collisions,
             co_safe.min_separation);
  double bd = 0, cd = 0, bt = 0, ct = 0;
  for (double x : baseline.dtw) bd += x;
  for (double x : co_safe.dtw) cd += x;
  for (double x : baseline.toc) bt += x;
  for (double x : co_safe.toc) ct += x;
  m["cosafe/dtw_reduction_percent"] = 100 * (bd - cd) / bd;
  m["cosafe/toc_reduction_percent"] = 100 * (bt - ct) / bt;
  m["env/num_agents"] = static_cast<double>(baseline.dtw.size());
  m["time/train_seconds"] = train_seconds;
  m["time/eval_seconds"] = 3.0;
  m["stage/0/steps"] = 1000;
  m["stage/0/final_mean_return"] = 12.5;
  m["stage/1/steps"] = 1000;
  m["stage/1/final_mean_return"] = 8.25;
  return m;
}

// Trial 0's hand-made scenario and paths (2 agents).
struct Trial {
  std::vector<Eigen::Vector2d> starts = {{1, 1}, {15, 1}};
  std::vector<Eigen::Vector2d> goals = {{15, 15}, {1, 15}};
  std::vector<double> d_s = {2.5, 3.5};
  std::vector<Path> joint_baseline = {{{1, 1}, {4, 5}, {9, 8}, {15, 15}},
                                      {{15, 1}, {12, 4}, {6, 10}, {1, 15}}};
  std::vector<Path> joint_co_safe = {{{1, 1}, {5, 4}, {10, 10}, {15, 15}},
                                     {{15, 1}, {11, 5}, {5, 11}, {1, 15}}};
  std::vector<Path> solo = {{{1, 1}, {8, 8}, {15, 15}}, {{15, 1}, {8, 8}, {1, 15}}};
};

store::Trajectory Joint(const std::string& name, const std::vector<Path>& paths) {
  store::Trajectory t;
  t.name = name;
  t.episode = 0;
  t.frame_dim = 2 * static_cast<int64_t>(paths.size());
  for (size_t k = 0; k < paths[0].size(); ++k) {
    for (const Path& p : paths) t.frames.insert(t.frames.end(), {p[k].x(), p[k].y()});
  }
  return t;
}

class Chapter2ReportTest : public testing::ChapterReportStoreTest {
 protected:
  Chapter2ReportTest() : ChapterReportStoreTest(11) {}

  // ChapterReportStoreTest::AddRun, tagged recipe=co_safe unless told.
  std::string AddRun(const std::string& experiment, uint64_t seed, RunStatus status,
                     const Metrics& metrics, const Metrics& earlier = {},
                     const std::map<std::string, std::string>& tags = {{"recipe", "co_safe"}}) {
    return ChapterReportStoreTest::AddRun(experiment, seed, status, metrics, earlier, tags);
  }

  void AddTrial(const std::string& run_id, const Trial& t) {
    store::Trajectory s;
    s.name = "co_safe/scenario";
    s.episode = 0;
    s.frame_dim = 6;
    for (size_t i = 0; i < t.starts.size(); ++i) {
      s.frames.insert(s.frames.end(), {t.starts[i].x(), t.starts[i].y(), t.goals[i].x(),
                                       t.goals[i].y(), t.d_s[i], 0.5});
    }
    ASSERT_TRUE(store_->PutTrajectory(run_id, s).ok());
    ASSERT_TRUE(
        store_->PutTrajectory(run_id, Joint("co_safe/baseline/joint", t.joint_baseline)).ok());
    ASSERT_TRUE(
        store_->PutTrajectory(run_id, Joint("co_safe/co_safe/joint", t.joint_co_safe)).ok());
    for (const char* v : {"baseline", "co_safe"}) {
      for (size_t i = 0; i < t.solo.size(); ++i) {
        ASSERT_TRUE(store_
                        ->PutTrajectory(
                            run_id, Joint(absl::StrCat("co_safe/", v, "/solo/", i), {t.solo[i]}))
                        .ok());
      }
    }
    ASSERT_TRUE(store_
                    ->LogParams(run_id, {{"environment.multi_agent.field_size", "18"},
                                         {"environment.multi_agent.dt", "0.1"}})
                    .ok());
  }

  // The expected trajectory figure of trial 0, built from the same paths.
  static std::string ExpectedField(const Trial& t, bool co_safe, const std::string& title) {
    report::CoSafeTrajectoryFigure f;
    f.title = title;
    f.field_size = 18;
    f.dt = 0.1;
    f.joint = co_safe ? t.joint_co_safe : t.joint_baseline;
    f.solo = t.solo;
    f.goals = t.goals;
    f.d_s = t.d_s;
    auto svg = report::RenderCoSafeTrajectories(f);
    EXPECT_TRUE(svg.ok()) << svg.status();
    return svg.ok() ? *svg : "";
  }

  // cosafe_2agents: seeds 0 and 1 (seed 0 also has an older finished run and
  // a failed newer one, and superseded points), cosafe_4agents: seed 3.
  void FillThesisExperiments() {
    AddRun("cosafe_2agents", 0, RunStatus::kFinished,
           CoSafeMetrics({{4321.5, 4321.5}, {90, 90}}, {{1, 1}, {1, 1}}, 1.0));
    const std::string seed0 =
        AddRun("cosafe_2agents", 0, RunStatus::kFinished, CoSafeMetrics(b0_, c0_, 120.0),
               {{"cosafe/baseline/total_dtw_mean", 5000.0}});
    AddTrial(seed0, trial_);
    AddRun("cosafe_2agents", 0, RunStatus::kFailed,
           CoSafeMetrics({{1717, 1717}, {70, 70}}, {{1, 1}, {1, 1}}, 1.0));
    AddRun("cosafe_2agents", 1, RunStatus::kFinished, CoSafeMetrics(b1_, c1_, 140.0));
    AddRun("cosafe_4agents", 3, RunStatus::kFinished, CoSafeMetrics(b4_, c4_, 300.0));
  }

  Variant b0_{{10.0, 6.0}, {12.0, 11.0}, 1.0, 2, 1.25};
  Variant c0_{{3.0, 2.5}, {9.0, 8.5}, 1.0, 1, 1.75};
  Variant b1_{{14.0, 8.0}, {13.0, 12.5}, 0.8, 3, 0.75};
  Variant c1_{{4.5, 3.0}, {10.0, 9.0}, 0.9, 0, 1.5};
  Variant b4_{{5, 6, 7, 8}, {10, 11, 12, 13}, 1.0, 0, 2.0};
  Variant c4_{{3, 4, 5, 6}, {9, 9, 9, 9}, 1.0, 0, 2.2};
  Trial trial_;
};

TEST_F(Chapter2ReportTest, TablesAreSeedMeansBesideTheThesis) {
  FillThesisExperiments();
  const std::string out = dir_.File("report");
  auto index = WriteChapter2Report(*store_, out);
  ASSERT_TRUE(index.ok()) << index.status();
  EXPECT_EQ(*index, out + "/index.html");
  const std::string md = ReadFile(out + "/chapter2.md");

  const std::string two = Subsection(md, "cosafe_2agents");
  ASSERT_FALSE(two.empty()) << md;
  EXPECT_THAT(two, HasSubstr("### cosafe_2agents: 2 agents, 2 seeds (0, 1)"));
  EXPECT_THAT(two, HasSubstr("| Ego | Total DTW [m] | Total ToC [s] | Success rate | "
                             "Collision events | Min separation [m] | Seeds |"));
  const std::vector<double> bd = {16.0, 22.0}, cd = {5.5, 7.5};  // totals per seed
  const std::vector<double> bt = {23.0, 25.5}, ct = {17.5, 19.0};
  EXPECT_EQ(Row(two, "Baseline"),
            absl::StrCat("| Baseline | ", MeanStdText(bd, 2), " | ", MeanStdText(bt, 2), " | ",
                         MeanStdText({1.0, 0.8}, 3), " | 5 | 0.75 | 2 |"));
  EXPECT_EQ(Row(two, "Co-safe"),
            absl::StrCat("| Co-safe | ", MeanStdText(cd, 2), " | ", MeanStdText(ct, 2), " | ",
                         MeanStdText({1.0, 0.9}, 3), " | 1 | 1.50 | 2 |"));
  EXPECT_EQ(Row(two, "Change, measured"),
            absl::StrCat("| Change, measured | ", ChangeOfMeans(bd, cd), " | ",
                         ChangeOfMeans(bt, ct), " |  |  |  |  |"));
  EXPECT_EQ(Row(two, "Thesis, Fig. 2.8"), absl::StrCat("| Thesis, Fig. 2.8 | ", kMinus, "64.1 % | ",
                                                       kMinus, "24.1 % |  |  |  |  |"));
  EXPECT_THAT(two, HasSubstr(absl::StrCat("Training time (time/train_seconds): ",
                                          MeanStdText({120.0, 140.0}, 1), " s per run.")));
  // Per agent: the means over seeds.
  EXPECT_EQ(Row(two, "0 (ego)"),
            absl::StrCat("| 0 (ego) | ", Fixed(12.0, 2), " | ", Fixed(3.75, 2), " | ",
                         ChangeOfMeans({10, 14}, {3, 4.5}), " | ", Fixed(12.5, 2), " | ",
                         Fixed(9.5, 2), " | ", ChangeOfMeans({12, 13}, {9, 10}), " |"));
  EXPECT_EQ(Row(two, "1"),
            absl::StrCat("| 1 | ", Fixed(7.0, 2), " | ", Fixed(2.75, 2), " | ",
                         ChangeOfMeans({6, 8}, {2.5, 3}), " | ", Fixed(11.75, 2), " | ",
                         Fixed(8.75, 2), " | ", ChangeOfMeans({11, 12.5}, {8.5, 9}), " |"));

  const std::string four = Subsection(md, "cosafe_4agents");
  ASSERT_FALSE(four.empty()) << md;
  EXPECT_EQ(Row(four, "Baseline"),
            absl::StrCat("| Baseline | ", MeanStdText({26}, 2), " | ", MeanStdText({46}, 2), " | ",
                         MeanStdText({1.0}, 3), " | 0 | 2.00 | 1 |"));
  EXPECT_EQ(Row(four, "Change, measured"),
            absl::StrCat("| Change, measured | ", ChangeOfMeans({26}, {18}), " | ",
                         ChangeOfMeans({46}, {36}), " |  |  |  |  |"));
  EXPECT_EQ(
      Row(four, "Thesis, Fig. 2.10"),
      absl::StrCat("| Thesis, Fig. 2.10 | ", kMinus, "44.7 % | ", kMinus, "28.4 % |  |  |  |  |"));

  // Missing experiments: a one-line note each; superseded data never shows.
  EXPECT_THAT(md, HasSubstr("Skipped: no finished runs of experiments cosafe_8agents[_suffix]."));
  EXPECT_THAT(md, HasSubstr("Skipped: no finished runs of experiments "
                            "cosafe_heterogeneous[_suffix]."));
  const std::string html = ReadFile(out + "/index.html");
  EXPECT_EQ(CheckMarkup(html), "");
  EXPECT_THAT(html, HasSubstr("Skipped: no finished runs of experiments cosafe_8agents"));
  EXPECT_THAT(html, HasSubstr(MeanStdText(bd, 2)));
  for (const std::string& s : {md, html}) {
    EXPECT_THAT(s, Not(HasSubstr("8643.00")));  // the older finished run
    EXPECT_THAT(s, Not(HasSubstr("3434.00")));  // the failed run
    EXPECT_THAT(s, Not(HasSubstr("5000.00")));  // the superseded point
  }
}

TEST_F(Chapter2ReportTest, FiguresAreRebuiltFromTrajectories) {
  FillThesisExperiments();
  const std::string out = dir_.File("report");
  ASSERT_TRUE(std::filesystem::create_directories(out));
  ASSERT_TRUE(report::WriteFileAtomically(out + "/fig_stale.svg", "<svg/>").ok());
  auto r = RenderChapter2Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  // Trial 0 of seed 0: the renderer's output on the hand-made paths, with
  // the run's field size and dt.
  const std::string base =
      ExpectedField(trial_, false, "cosafe_2agents, seed 0, trial 0: (a) baseline ego");
  const std::string co =
      ExpectedField(trial_, true, "cosafe_2agents, seed 0, trial 0: (b) co-safe ego");
  ASSERT_EQ(r->figures.count("fig_cosafe_2agents_trajectories_baseline.svg"), 1u);
  EXPECT_EQ(r->figures.at("fig_cosafe_2agents_trajectories_baseline.svg"),
            report::StandaloneSvg(base));
  EXPECT_EQ(r->figures.at("fig_cosafe_2agents_trajectories_co_safe.svg"),
            report::StandaloneSvg(co));
  EXPECT_THAT(r->index_html, HasSubstr(base));
  EXPECT_THAT(r->index_html, HasSubstr(co));
  // Bars: per-agent seed means with the std over seeds as error bars.
  report::CoSafeBarFigure dtw =
      CoSafeBars("dtw", "(a) DTW per agent, cosafe_2agents", {12.0, 7.0}, {3.75, 2.75},
                 {std::sqrt(8.0), std::sqrt(2.0)}, {std::sqrt(1.125), std::sqrt(0.125)});
  auto dtw_svg = report::RenderCoSafeBars(dtw);
  ASSERT_TRUE(dtw_svg.ok()) << dtw_svg.status();
  ASSERT_EQ(r->figures.count("fig_cosafe_2agents_dtw.svg"), 1u);
  EXPECT_EQ(r->figures.at("fig_cosafe_2agents_dtw.svg"), report::StandaloneSvg(*dtw_svg));
  EXPECT_EQ(r->figures.count("fig_cosafe_2agents_toc.svg"), 1u);
  // 4 agents: bars, but no trajectories stored, so no trajectory figure.
  EXPECT_EQ(r->figures.count("fig_cosafe_4agents_dtw.svg"), 1u);
  EXPECT_EQ(r->figures.count("fig_cosafe_4agents_trajectories_co_safe.svg"), 0u);

  ASSERT_TRUE(WriteChapter2Report(*store_, out).ok());
  for (const auto& [name, svg] : r->figures) {
    EXPECT_EQ(ReadFile(out + "/" + name), svg) << name;
    EXPECT_EQ(CheckMarkup(svg), "") << name;
  }
  EXPECT_FALSE(std::filesystem::exists(out + "/fig_stale.svg"));
  EXPECT_THAT(ReadFile(out + "/chapter2.md"),
              HasSubstr("fig_cosafe_2agents_trajectories_baseline.svg"));
}

TEST_F(Chapter2ReportTest, QuickAndFullRunsAreSeparateTables) {
  AddRun("cosafe_2agents_quick", 0, RunStatus::kFinished,
         CoSafeMetrics({{30, 20}, {15, 15}}, {{20, 10}, {14, 13}}, 10.0));
  AddRun("cosafe_2agents", 0, RunStatus::kFinished,
         CoSafeMetrics({{10, 6}, {12, 11}}, {{3, 2.5}, {9, 8.5}}, 100.0));
  auto r = RenderChapter2Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  const std::string& md = r->chapter2_md;
  const std::string full = Subsection(md, "cosafe_2agents");
  const std::string quick = Subsection(md, "cosafe_2agents_quick");
  ASSERT_FALSE(full.empty());
  ASSERT_FALSE(quick.empty());
  EXPECT_LT(md.find("### cosafe_2agents:"), md.find("### cosafe_2agents_quick:"));
  EXPECT_THAT(Row(full, "Baseline"), HasSubstr(absl::StrCat("| ", MeanStdText({16}, 2), " |")));
  EXPECT_THAT(Row(full, "Baseline"), HasSubstr(" | 1 |"));
  EXPECT_THAT(Row(quick, "Baseline"), HasSubstr(absl::StrCat("| ", MeanStdText({50}, 2), " |")));
  EXPECT_THAT(Row(quick, "Co-safe"), HasSubstr(absl::StrCat("| ", MeanStdText({30}, 2), " |")));
  EXPECT_THAT(Row(quick, "Change, measured"), HasSubstr(ChangeOfMeans({50}, {30})));
  EXPECT_THAT(quick, HasSubstr("| Thesis, Fig. 2.8 |"));
  EXPECT_EQ(r->figures.count("fig_cosafe_2agents_quick_dtw.svg"), 1u);
  EXPECT_EQ(r->figures.count("fig_cosafe_2agents_dtw.svg"), 1u);
}

TEST_F(Chapter2ReportTest, OtherExperimentsAreBeyondTheThesis) {
  // Three agents in the 2-agent experiment; an 8-agent run; another
  // experiment tagged recipe=co_safe; a run without results; a Q-filter run.
  Metrics three = CoSafeMetrics({{3, 3, 3}, {5, 5, 5}}, {{2, 2, 2}, {4, 4, 4}}, 1.0);
  AddRun("cosafe_2agents", 0, RunStatus::kFinished, three);
  AddRun("cosafe_8agents", 0, RunStatus::kFinished,
         CoSafeMetrics({{1, 1, 1, 1, 1, 1, 1, 1}, {2, 2, 2, 2, 2, 2, 2, 2}},
                       {{1, 1, 1, 1, 1, 1, 1, 0.5}, {2, 2, 2, 2, 2, 2, 2, 1}}, 1.0));
  AddRun("my_swarm", 4, RunStatus::kFinished,
         CoSafeMetrics({{4, 4}, {6, 6}}, {{2, 2}, {5, 5}}, 1.0));
  AddRun("cosafe_heterogeneous", 2, RunStatus::kFinished, {{"train/mean_return", 1.0}});
  AddRun("dubins_table_3_1_filtered", 0, RunStatus::kFinished, {{"eval/filtered/mean_return", 7.0}},
         {}, {{"recipe", "q_filter"}});
  auto r = RenderChapter2Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  const std::string& md = r->chapter2_md;
  EXPECT_EQ(Row(Subsection(md, "cosafe_2agents"), "Thesis"),
            "| Thesis | beyond the thesis (3 agents) | beyond the thesis (3 "
            "agents) |  |  |  |  |");
  const std::string eight = Subsection(md, "cosafe_8agents");
  EXPECT_THAT(eight, HasSubstr("8 agents, 1 seed (0)"));
  EXPECT_EQ(Row(eight, "Thesis"), "| Thesis | beyond the thesis | beyond the thesis |  |  |  |  |");
  EXPECT_EQ(Row(eight, "Change, measured"),
            absl::StrCat("| Change, measured | ", ChangeOfMeans({8}, {7.5}), " | ",
                         ChangeOfMeans({16}, {15}), " |  |  |  |  |"));
  EXPECT_THAT(md, HasSubstr("## Other co-safe experiments (beyond the thesis)"));
  EXPECT_THAT(Row(Subsection(md, "my_swarm"), "Baseline"),
              HasSubstr(absl::StrCat("| ", MeanStdText({8}, 2), " |")));
  EXPECT_THAT(Subsection(md, "cosafe_heterogeneous"),
              HasSubstr("Without co-safe results "
                        "(cosafe/co_safe/total_dtw_mean), left out: "));
  EXPECT_THAT(md, Not(HasSubstr("dubins")));
}

TEST_F(Chapter2ReportTest, RunReportHasTheCoSafeSection) {
  const std::string run =
      AddRun("cosafe_2agents", 0, RunStatus::kFinished, CoSafeMetrics(b0_, c0_, 120.0));
  AddTrial(run, trial_);
  ASSERT_TRUE(store_
                  ->PutArtifact(run, "animation_co_safe.svg", "image/svg+xml",
                                "<svg><script>alert(1)</script></svg>")
                  .ok());
  auto html = RenderRunReport(*store_, run);
  ASSERT_TRUE(html.ok()) << html.status();
  EXPECT_EQ(CheckMarkup(*html), "");
  EXPECT_THAT(*html, HasSubstr("Co-safe evaluation (thesis \xC2\xA7"
                               "2.5)"));
  // Totals: mean ± std over the trials as stored, the change and the thesis.
  EXPECT_THAT(*html,
              HasSubstr("16.00 \xC2\xB1 4.00"));  // baseline DTW, std 0.25 x
  EXPECT_THAT(*html, HasSubstr("5.50 \xC2\xB1 1.38"));
  EXPECT_THAT(*html, HasSubstr(ChangeOfMeans({16}, {5.5})));
  EXPECT_THAT(*html, HasSubstr("thesis (2 agents, Fig. 2.8)"));
  EXPECT_THAT(*html, HasSubstr(absl::StrCat(kMinus, "64.1 %")));
  // Fields rebuilt from the trajectories, and the animation rebuilt (not the
  // stored artifact, which a script would have kept out anyway).
  EXPECT_THAT(*html, HasSubstr(ExpectedField(trial_, false, "(a) Baseline ego, trial 0")));
  EXPECT_THAT(*html, HasSubstr(ExpectedField(trial_, true, "(b) Co-safe ego, trial 0")));
  EXPECT_THAT(*html, HasSubstr("<animate"));
  EXPECT_THAT(*html, Not(HasSubstr("<script")));
  // The generic trajectory plots and "Other metrics" leave the co-safe data
  // out.
  EXPECT_THAT(*html, Not(HasSubstr("Trajectories co_safe")));
  EXPECT_THAT(*html, Not(HasSubstr("cosafe/co_safe/total_dtw_mean")));
}

TEST_F(Chapter2ReportTest, EmptyStoreIsAllNotes) {
  auto r = RenderChapter2Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  for (const char* stem :
       {"cosafe_2agents", "cosafe_4agents", "cosafe_8agents", "cosafe_heterogeneous"}) {
    EXPECT_THAT(r->chapter2_md, HasSubstr(absl::StrCat("Skipped: no finished runs of experiments ",
                                                       stem, "[_suffix].")));
  }
  // Only the figures computed from the world itself (Figs. 2.3-2.4).
  ASSERT_EQ(r->figures.size(), 2u);
  EXPECT_EQ(r->figures.count("fig_2_3_eq24_series.svg"), 1u);
  EXPECT_EQ(r->figures.count("fig_2_4_epsilon.svg"), 1u);
  EXPECT_THAT(r->chapter2_md, Not(HasSubstr("Other co-safe")));
}

TEST_F(Chapter2ReportTest, Eq24SectionIsTheWorldsMeasuredError) {
  auto r = RenderChapter2Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  auto measured = experiment::MeasureEq24Error(experiment::ApproxErrorOptions{});
  ASSERT_TRUE(measured.ok()) << measured.status();
  char row[256];
  std::snprintf(row, sizeof row, "| eq. 2.4 as written (one step behind) | %.4f | %.4f | %.3f | %lld |",
                measured->thesis.mean_abs_error, measured->thesis.max_mean_abs_error,
                measured->thesis.max_abs_error, static_cast<long long>(measured->thesis.samples));
  EXPECT_THAT(r->chapter2_md, HasSubstr(row));
  EXPECT_THAT(r->chapter2_md, HasSubstr("| thesis bound |  | 0.001 | 0.02 |  |"));
  EXPECT_THAT(r->figures.at("fig_2_4_epsilon.svg"), HasSubstr("<svg"));
}

TEST_F(Chapter2ReportTest, CliChapterFlag) {
#ifndef COSAFE_CLI_BINARY
  GTEST_SKIP() << "COSAFE_CLI_BINARY not defined (the cosafe binary is not built)";
#else
  FillThesisExperiments();
  const std::string out = dir_.File("cli_report");
  ASSERT_EQ(RunChapterCli(2, out), 0) << ReadFile(dir_.File("err.txt"));
  EXPECT_EQ(ReadFile(dir_.File("out.txt")), out + "/index.html\n");
  EXPECT_THAT(ReadFile(out + "/chapter2.md"), HasSubstr("| Thesis, Fig. 2.8 |"));
  EXPECT_TRUE(std::filesystem::exists(out + "/fig_cosafe_2agents_trajectories_co_safe.svg"));
  EXPECT_EQ(RunChapterCli(4, out), 2);
#endif
}

}  // namespace
}  // namespace cosafe::cli
