// `cosafe report --chapter 3` (clients/cli/chapter3_report.{h,cc}) on a
// temp-file store filled the way the learner fills it: Table 3.1 from 3
// methods x 2 seeds (newest FINISHED run per seed; an older finished run and
// FAILED runs are ignored; latest points count), the computed thesis
// pattern, Fig. 3.5 with one Alg. 1 cross per panel, Table 3.2 and the soft
// limb (Figs. 3.7-3.8 rebuilt from a stored grid and trajectories, or the
// stored SVG artifacts when the data is absent), skipped sections, and the
// CLI flag path through the built binary.
#include "clients/cli/chapter3_report.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/soft_limb_eval.h"
#include "libs/report/soft_limb_figures.h"
#include "libs/store/metrics_store.h"
#include "tests/clients/cli/chapter_report_test_util.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::cli {
namespace {

using report::testing::CheckMarkup;
using report::testing::CountOf;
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

// The d attributes of the <path> elements stroked with `colour`.
std::vector<std::string> PathsWithStroke(const std::string& svg, const std::string& colour) {
  std::vector<std::string> out;
  const std::string stroke = "stroke=\"" + colour + "\"";
  for (size_t pos = svg.find("<path d=\""); pos != std::string::npos;
       pos = svg.find("<path d=\"", pos + 1)) {
    const size_t end = svg.find("/>", pos);
    const std::string element = svg.substr(pos, end - pos);
    if (element.find(stroke) == std::string::npos) continue;
    const size_t d = pos + 9;
    out.push_back(svg.substr(d, svg.find('"', d) - d));
  }
  return out;
}

// A limb trajectory in the learner's kLimbFrame* layout: frame n at
// (theta_x[n], theta_y[n]) with V = value[n]; every other column holds a
// value the figures must not use.
store::Trajectory LimbTrajectory(const std::string& name, const std::vector<double>& theta_x,
                                 const std::vector<double>& theta_y,
                                 const std::vector<double>& value) {
  store::Trajectory t;
  t.name = name;
  t.episode = 0;
  t.frame_dim = experiment::kLimbFrameDim;
  for (size_t n = 0; n < theta_x.size(); ++n) {
    std::vector<double> row(experiment::kLimbFrameDim, 77.0);
    row[experiment::kLimbFrameTime] = 0.1 * static_cast<double>(n);
    row[experiment::kLimbFrameThetaX] = theta_x[n];
    row[experiment::kLimbFrameThetaY] = theta_y[n];
    row[experiment::kLimbFrameValue] = value[n];
    row[experiment::kLimbFrameHasValue] = 1.0;
    t.frames.insert(t.frames.end(), row.begin(), row.end());
  }
  return t;
}

class Chapter3ReportTest : public testing::ChapterReportStoreTest {
 protected:
  Chapter3ReportTest() : ChapterReportStoreTest(7) {}

  static Metrics Eval(const std::string& policy, double ret, double safety) {
    return {{absl::StrCat("eval/", policy, "/mean_return"), ret},
            {absl::StrCat("eval/", policy, "/safety_rate"), safety}};
  }

  // Filtered-policy runs: eval/filtered plus a task eval that must not be
  // used, the eps2 sweep and Alg. 1's estimate.
  static Metrics FilteredRun(double ret, double safety, double alg1, double sweep_shift) {
    Metrics m = Eval("filtered", ret, safety);
    m["eval/task/mean_return"] = 99.0;
    m["eval/task/safety_rate"] = 0.0;
    const double eps2[] = {0.0, 0.5, 1.0};
    for (int k = 0; k < 3; ++k) {
      m[absl::StrCat("sweep/", k, "/eps2")] = eps2[k];
      m[absl::StrCat("sweep/", k, "/mean_return")] = 20.0 - 10.0 * eps2[k] + sweep_shift;
      m[absl::StrCat("sweep/", k, "/safety_rate")] = 0.5 + 0.5 * eps2[k];
    }
    m["alg1/eps2"] = alg1;
    return m;
  }

  // 3 methods x 2 seeds; seed 1 of the filtered method also has an older
  // finished run and a failed one (older and newer), all to be ignored.
  void FillTable31(double lr_return_seed2 = 3.5) {
    AddRun("dubins_table_3_1_filtered", 1, RunStatus::kFinished, Eval("filtered", -500, 0.0));
    AddRun("dubins_table_3_1_filtered", 1, RunStatus::kFailed, Eval("filtered", 900, 0.0));
    AddRun("dubins_table_3_1_filtered", 1, RunStatus::kFinished, FilteredRun(7.0, 1.0, 0.4, 0.0),
           {{"eval/filtered/mean_return", 1000.0}});
    AddRun("dubins_table_3_1_filtered", 2, RunStatus::kFinished, FilteredRun(9.5, 1.0, 0.6, 2.0));
    AddRun("dubins_table_3_1_filtered", 2, RunStatus::kFailed, Eval("filtered", 800, 0.0));
    AddRun("dubins_table_3_1_lr", 1, RunStatus::kFinished, Eval("task", 2.0, 1.0));
    AddRun("dubins_table_3_1_lr", 2, RunStatus::kFinished, Eval("task", lr_return_seed2, 1.0));
    AddRun("dubins_table_3_1_unconstrained", 1, RunStatus::kFinished, Eval("task", 40.0, 0.0));
    AddRun("dubins_table_3_1_unconstrained", 2, RunStatus::kFinished, Eval("task", 55.0, 0.05));
  }
};

TEST_F(Chapter3ReportTest, Table31NumbersPatternAndSkippedSections) {
  FillTable31();
  const std::string out = dir_.File("report");
  auto index = WriteChapter3Report(*store_, out);
  ASSERT_TRUE(index.ok()) << index.status();
  EXPECT_EQ(*index, out + "/index.html");

  const std::string md = ReadFile(out + "/table_3_1.md");
  EXPECT_THAT(md, HasSubstr("| Method | Average episodic return | Safety rate | Seeds | "
                            "Thesis return | Thesis safety rate |"));
  EXPECT_EQ(Row(md, "Filtered policy"),
            absl::StrCat("| Filtered policy | ", MeanStdText({7.0, 9.5}, 2), " | ",
                         MeanStdText({1.0, 1.0}, 3),
                         " | 2 | 7.08 \xC2\xB1 3.37 | "
                         "1.000 \xC2\xB1 0.000 |"));
  EXPECT_EQ(Row(md, "LR (SAC-Lagrangian)"),
            absl::StrCat("| LR (SAC-Lagrangian) | ", MeanStdText({2.0, 3.5}, 2), " | ",
                         MeanStdText({1.0, 1.0}, 3),
                         " | 2 | 2.84 \xC2\xB1 2.34 | "
                         "1.000 \xC2\xB1 0.000 |"));
  EXPECT_EQ(Row(md, "Unconstrained task policy"),
            absl::StrCat("| Unconstrained task policy | ", MeanStdText({40.0, 55.0}, 2), " | ",
                         MeanStdText({0.0, 0.05}, 3),
                         " | 2 | 46.38 \xC2\xB1 20.37 | "
                         "0.017 \xC2\xB1 0.051 |"));
  EXPECT_THAT(Row(md, "Reward Penalty"), HasSubstr("| no runs | no runs | 0 |"));
  EXPECT_THAT(Row(md, "Recovery RL [47] (RSPO in the thesis)"),
              HasSubstr("| 13.37 \xC2\xB1 4.61 |"));
  EXPECT_THAT(md, HasSubstr("Thesis pattern"));
  EXPECT_THAT(md, HasSubstr("): holds"));
  EXPECT_THAT(md, Not(HasSubstr("NOT")));

  // Absent sections: a one-line note each, in the markdown and the page.
  EXPECT_THAT(ReadFile(out + "/table_3_2.md"), HasSubstr("Skipped: no finished runs of "
                                                         "experiments dubins_table_3_2"));
  EXPECT_THAT(ReadFile(out + "/soft_limb.md"), HasSubstr("Skipped: no finished runs of "
                                                         "experiments soft_limb_safety_filter"));
  const std::string html = ReadFile(out + "/index.html");
  EXPECT_EQ(CheckMarkup(html), "");
  EXPECT_THAT(html, HasSubstr("Skipped: no finished runs of experiments dubins_table_3_2"));
  EXPECT_THAT(html, HasSubstr("Skipped: no finished runs of experiments soft_limb_safety_filter"));
  EXPECT_THAT(html, Not(HasSubstr("<script")));
  EXPECT_THAT(html, Not(HasSubstr("1000.00")));  // the superseded point and runs
  EXPECT_THAT(html, Not(HasSubstr("-500")));
}

TEST_F(Chapter3ReportTest, PatternFailsWhenAnotherSafeMethodEarnsMore) {
  FillTable31(/*lr_return_seed2=*/30.0);
  auto r = RenderChapter3Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_THAT(r->table_3_1_md, HasSubstr("does NOT hold: LR (SAC-Lagrangian) (16.00)"));
}

TEST_F(Chapter3ReportTest, Fig35HasBothPanelsAndOneAlg1CrossEach) {
  FillTable31();
  const std::string out = dir_.File("report");
  ASSERT_TRUE(WriteChapter3Report(*store_, out).ok());
  const std::string svg = ReadFile(out + "/fig_3_5.svg");
  ASSERT_FALSE(svg.empty());
  EXPECT_EQ(CheckMarkup(svg), "");
  EXPECT_THAT(svg, HasSubstr("xmlns=\"http://www.w3.org/2000/svg\""));
  EXPECT_THAT(svg, HasSubstr("Average episodic return"));
  EXPECT_THAT(svg, HasSubstr("Safety rate"));
  // Alg. 1's estimate: mean of 0.4 and 0.6. Per panel one cross (two
  // lines) plus its legend sample (two lines).
  EXPECT_EQ(CountOf(svg, "Alg. 1: eps2 = 0.5<"), 2u);
  EXPECT_EQ(CountOf(svg, "stroke=\"#0000ff\""), 8u);
  const std::vector<std::string> panels = absl::StrSplit(svg, "<g class=\"panel\">");
  ASSERT_EQ(panels.size(), 3u);  // prologue + two panels
  EXPECT_EQ(CountOf(panels[1], "stroke=\"#0000ff\""), 4u);
  EXPECT_EQ(CountOf(panels[2], "stroke=\"#0000ff\""), 4u);

  // The sweep table: per eps2 mean over the two seeds (shift 0 and 2).
  const std::string html = ReadFile(out + "/index.html");
  EXPECT_THAT(html, HasSubstr(MeanStdText({20.0, 22.0}, 2)));  // eps2 = 0
  EXPECT_THAT(html, HasSubstr(MeanStdText({15.0, 17.0}, 2)));  // eps2 = 0.5
  EXPECT_THAT(html, HasSubstr(MeanStdText({10.0, 12.0}, 2)));  // eps2 = 1
}

TEST_F(Chapter3ReportTest, Fig35WithReturnsOnlyHasOnePanel) {
  for (uint64_t seed : {1u, 2u}) {
    AddRun("dubins_table_3_1_filtered_quick", seed, RunStatus::kFinished,
           {{"sweep/0/eps2", 0.0},
            {"sweep/0/mean_return", 4.0 + static_cast<double>(seed)},
            {"sweep/1/eps2", 2.0},
            {"sweep/1/mean_return", 1.0},
            {"sweep/2/mean_return", 9.0},
            {"alg1/eps2", 1.0}});
  }
  auto r = RenderChapter3Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(CountOf(r->fig_3_5_svg, "<g class=\"panel\">"), 1u);
  EXPECT_EQ(CountOf(r->fig_3_5_svg, "stroke=\"#0000ff\""), 4u);
  EXPECT_THAT(r->index_html, HasSubstr("Experiment dubins_table_3_1_filtered_quick"));
  EXPECT_THAT(r->index_html, HasSubstr("2 sweep point(s) without sweep/&lt;k&gt;/eps2 ignored"));
  // No eval metrics: the Table 3.1 row says so and the pattern cannot be checked.
  EXPECT_THAT(Row(r->table_3_1_md, "Filtered policy"), HasSubstr("| no data | no data | 0 |"));
  EXPECT_THAT(r->table_3_1_md, HasSubstr("cannot be checked"));
}

TEST_F(Chapter3ReportTest, EmptyStoreSkipsEverySectionAndRemovesStaleFigure) {
  const std::string out = dir_.File("report");
  std::filesystem::create_directories(out);
  {
    std::FILE* f = std::fopen((out + "/fig_3_5.svg").c_str(), "w");
    std::fclose(f);
  }
  auto index = WriteChapter3Report(*store_, out);
  ASSERT_TRUE(index.ok()) << index.status();
  EXPECT_FALSE(std::filesystem::exists(out + "/fig_3_5.svg"));
  EXPECT_THAT(ReadFile(out + "/table_3_1.md"), HasSubstr("Skipped"));
  const std::string html = ReadFile(*index);
  EXPECT_EQ(CheckMarkup(html), "");
  EXPECT_EQ(CountOf(html, "Skipped"), 4u);
}

TEST_F(Chapter3ReportTest, Table32AndSoftLimb) {
  for (uint64_t seed : {1u, 2u}) {
    Metrics m;
    const double ppo = seed == 1 ? 0.96 : 1.0;
    for (const char* p : {"co_trained", "ppo", "ddpg", "td3", "random"}) {
      const bool is_ppo = std::string(p) == "ppo";
      m[absl::StrCat("wrap/", p, "/safety_rate")] = is_ppo ? ppo : 1.0;
      m[absl::StrCat("wrap/", p, "/unfiltered_safety_rate")] = 0.2 * static_cast<double>(seed);
      m[absl::StrCat("wrap/", p, "/mean_return")] = 5.0 * static_cast<double>(seed);
      m[absl::StrCat("wrap/", p, "/intervention_rate")] = 0.1;
    }
    AddRun("dubins_table_3_2", seed, RunStatus::kFinished, m);
  }
  const std::string limb = AddRun("soft_limb_safety_filter", 1, RunStatus::kFinished,
                                  {{"limb/unfiltered/max_theta_deg", 41.0},
                                   {"limb/filtered/max_theta_deg", 27.5},
                                   {"limb/unfiltered/time_outside_fraction", 0.3},
                                   {"limb/filtered/time_outside_fraction", 0.0},
                                   {"limb/hw/0/eps2", 0.0},
                                   {"limb/hw/0/mean_time_to_unsafe_s", 2.0},
                                   {"limb/hw/1/eps2", 45.0},
                                   {"limb/hw/1/mean_time_to_unsafe_s", 5.0},
                                   {"limb/hw/2/eps2", 90.0},
                                   {"limb/hw/2/mean_time_to_unsafe_s", 4.0},
                                   {"limb/hw/2/safety_rate", 0.8}});
  ASSERT_TRUE(store_
                  ->PutArtifact(limb, "fig_3_7.svg", "image/svg+xml",
                                "<?xml version=\"1.0\"?>\n<svg xmlns=\"http://www.w3.org/2000/"
                                "svg\" width=\"10\" height=\"10\"><circle id=\"limb37\" cx=\"5\" "
                                "cy=\"5\" r=\"4\"/></svg>\n")
                  .ok());
  ASSERT_TRUE(store_
                  ->PutArtifact(limb, "fig_3_8.svg", "image/svg+xml",
                                "<svg width=\"10\" height=\"10\" onload=\"alert(1)\"></svg>")
                  .ok());

  auto r = RenderChapter3Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(Row(r->table_3_2_md, "PPO"),
            absl::StrCat("| PPO | ", MeanStdText({0.96, 1.0}, 3), " | ", MeanStdText({0.2, 0.4}, 3),
                         " | ", MeanStdText({5.0, 10.0}, 2), " | ", MeanStdText({0.1, 0.1}, 3),
                         " | 2 | 0.988 \xC2\xB1 0.023 |"));
  EXPECT_THAT(Row(r->table_3_2_md, "Co-trained policy"), HasSubstr("| 1.0 \xC2\xB1 0.0 |"));

  EXPECT_THAT(Row(r->soft_limb_md, "max \\|theta\\| [deg]"),
              HasSubstr("| 41.00 \xC2\xB1 0.00 | 27.50 \xC2\xB1 0.00 | 1 |"));
  EXPECT_THAT(Row(r->soft_limb_md, "90"),
              HasSubstr("| 4.00 \xC2\xB1 0.00 | 0.800 \xC2\xB1 0.000 |"));
  EXPECT_THAT(r->soft_limb_md,
              HasSubstr("NOT monotone in eps2: it drops from 5.00 s at eps2 = 45 to 4.00 s at "
                        "eps2 = 90"));
  EXPECT_THAT(r->index_html, HasSubstr("id=\"limb37\""));  // fig_3_7 embedded
  EXPECT_THAT(r->index_html, Not(HasSubstr("alert(1)")));  // fig_3_8 refused
  EXPECT_THAT(r->index_html, HasSubstr("fig_3_8.svg of run"));
  EXPECT_THAT(r->soft_limb_md, HasSubstr("Figure: artifact `fig_3_7.svg` of run"));
  // No grid or trajectories: nothing rebuilt, so no figure files.
  EXPECT_TRUE(r->fig_3_7_svg.empty());
  EXPECT_TRUE(r->fig_3_8_svg.empty());
  EXPECT_EQ(CheckMarkup(r->index_html), "");
  EXPECT_THAT(r->table_3_1_md, HasSubstr("Skipped"));
  EXPECT_TRUE(r->fig_3_5_svg.empty());
}

// A 4 x 3 value grid, V = 30 - |theta_x| - |theta_y|, as
// experiment::LimbValueGridCsv writes it (y outer, x inner).
constexpr double kGridXs[] = {-30.0, -10.0, 10.0, 30.0};
constexpr double kGridYs[] = {-20.0, 0.0, 20.0};
double GridValue(double x, double y) { return 30.0 - std::abs(x) - std::abs(y); }

std::string GridCsv() {
  std::string csv = "theta_x_deg,theta_y_deg,value,inside_circle\n";
  for (double y : kGridYs) {
    for (double x : kGridXs) {
      absl::StrAppend(&csv, x, ",", y, ",", GridValue(x, y), ",",
                      std::hypot(x, y) < 30.0 ? 1 : 0, "\n");
    }
  }
  return csv;
}

// Frames of the test's trajectories.
const std::vector<double> kUnfilteredX = {0, 12, 35, 10, -33};
const std::vector<double> kUnfilteredY = {0, 10, 2, -36, 0};
const std::vector<double> kFilteredX = {0, 8, 20, 5};
const std::vector<double> kFilteredY = {0, 6, 1, -20};
const std::vector<double> kHwX = {0, 5, 10, 15, 20, 25};
const std::vector<double> kHwY = {0, -4, -8, -12, -16, -20};
// V per frame of limb/hw/<k>, k = 0, 1, 2.
const std::vector<std::vector<double>> kHwValues = {{60, 60, 60, 60, 60, 60},
                                                    {80, 70, 10, 5, 60, 60},
                                                    {10, 20, 30, 40, 50, 60}};
constexpr double kHwEps2[] = {0.0, 45.0, 90.0};
constexpr double kHwTime[] = {2.0, 5.0, 7.25};

TEST_F(Chapter3ReportTest, SoftLimbFiguresRebuiltFromData) {
  Metrics m = {{"limb/filtered/max_theta_deg", 27.5}, {"filter/eps2", 45.0}};
  for (int k = 0; k < 3; ++k) {
    m[absl::StrCat("limb/hw/", k, "/eps2")] = kHwEps2[k];
    m[absl::StrCat("limb/hw/", k, "/mean_time_to_unsafe_s")] = kHwTime[k];
  }
  const std::string run = AddRun("soft_limb_safety_filter", 1, RunStatus::kFinished, m);
  ASSERT_TRUE(store_->PutArtifact(run, "limb_value_grid.csv", "text/csv", GridCsv()).ok());
  ASSERT_TRUE(store_
                  ->PutTrajectory(run, LimbTrajectory("limb/unfiltered", kUnfilteredX,
                                                      kUnfilteredY, {0, 0, 0, 0, 0}))
                  .ok());
  ASSERT_TRUE(
      store_->PutTrajectory(run, LimbTrajectory("limb/filtered", kFilteredX, kFilteredY,
                                                {0, 0, 0, 0}))
          .ok());
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(store_
                    ->PutTrajectory(run, LimbTrajectory(absl::StrCat("limb/hw/", k), kHwX, kHwY,
                                                        kHwValues[static_cast<size_t>(k)]))
                    .ok());
  }
  // An older seed's run with only artifacts: not used, the data wins.
  const std::string old = AddRun("soft_limb_safety_filter", 2, RunStatus::kFinished, {});
  ASSERT_TRUE(store_->PutArtifact(old, "fig_3_7.svg", "image/svg+xml",
                                  "<svg><circle id=\"stale37\"/></svg>").ok());

  const std::string out = dir_.File("report");
  ASSERT_TRUE(WriteChapter3Report(*store_, out).ok());
  const std::string fig37 = ReadFile(out + "/fig_3_7.svg");
  const std::string fig38 = ReadFile(out + "/fig_3_8.svg");
  for (const std::string* svg : {&fig37, &fig38}) {
    ASSERT_EQ(svg->rfind("<svg ", 0), 0u);
    EXPECT_EQ(CheckMarkup(*svg), "");
    EXPECT_EQ(svg->find("nan"), std::string::npos);
    EXPECT_EQ(svg->find("NaN"), std::string::npos);
  }

  // Fig. 3.7: the figure of the data written out here, the learner's way.
  report::LimbValueFigure f7;
  f7.value.xs.assign(std::begin(kGridXs), std::end(kGridXs));
  f7.value.ys.assign(std::begin(kGridYs), std::end(kGridYs));
  for (double y : kGridYs) {
    for (double x : kGridXs) f7.value.values.push_back(GridValue(x, y));
  }
  f7.contour_levels = {0.0, 90.0, 45.0};
  for (size_t n = 0; n < kUnfilteredX.size(); ++n) {
    f7.unfiltered.push_back({kUnfilteredX[n], kUnfilteredY[n]});
  }
  for (size_t n = 0; n < kFilteredX.size(); ++n) {
    f7.filtered.push_back({kFilteredX[n], kFilteredY[n]});
  }
  auto expected37 = report::RenderLimbValueFigure(f7);
  ASSERT_TRUE(expected37.ok()) << expected37.status();
  EXPECT_EQ(fig37, *expected37);
  // One path per trajectory, with a segment per frame step.
  const std::vector<std::string> unfiltered = PathsWithStroke(fig37, report::kLimbUnfilteredColour);
  const std::vector<std::string> filtered = PathsWithStroke(fig37, report::kLimbFilteredColour);
  ASSERT_EQ(unfiltered.size(), 1u);
  ASSERT_EQ(filtered.size(), 1u);
  EXPECT_EQ(CountOf(unfiltered[0], "L"), 4u);
  EXPECT_EQ(CountOf(filtered[0], "L"), 3u);
  EXPECT_THAT(fig37, HasSubstr("V = 45"));  // the run's filter/eps2 contour

  // Fig. 3.8: three panels titled with the stored eps2 and mean time.
  report::LimbEps2Figure f8;
  for (size_t k = 0; k < 3; ++k) {
    report::LimbEps2Panel p;
    p.eps2 = kHwEps2[k];
    p.mean_time_s = kHwTime[k];
    p.trials = 5;
    for (size_t n = 0; n < kHwX.size(); ++n) p.theta_deg.push_back({kHwX[n], kHwY[n]});
    p.value = kHwValues[k];
    f8.panels.push_back(std::move(p));
  }
  auto expected38 = report::RenderLimbEps2Figure(f8);
  ASSERT_TRUE(expected38.ok()) << expected38.status();
  EXPECT_EQ(fig38, *expected38);
  EXPECT_EQ(CountOf(fig38, "width=\"460\" height=\"300\" viewBox"), 3u);
  EXPECT_THAT(fig38, HasSubstr("eps2 = 0: t = 2.0 s (5 trials)"));
  EXPECT_THAT(fig38, HasSubstr("eps2 = 45: t = 5.0 s (5 trials)"));
  EXPECT_THAT(fig38, HasSubstr("eps2 = 90: t = 7.2 s (5 trials)"));
  // Runs of V > eps2: panel 0 one (above), panel 1 three (above, below,
  // above), panel 2 one (below).
  EXPECT_EQ(PathsWithStroke(fig38, report::kLimbAboveColour).size(), 3u);
  EXPECT_EQ(PathsWithStroke(fig38, report::kLimbBelowColour).size(), 2u);

  // Both inline in the page, the stale artifact not.
  const std::string html = ReadFile(out + "/index.html");
  EXPECT_EQ(CheckMarkup(html), "");
  EXPECT_THAT(html, HasSubstr(fig37.substr(0, fig37.find('>'))));
  EXPECT_THAT(html, HasSubstr("eps2 = 45: t = 5.0 s (5 trials)"));
  EXPECT_THAT(html, Not(HasSubstr("stale37")));
  EXPECT_THAT(html, HasSubstr(absl::StrCat("Fig. 3.7, rebuilt from run ", run)));
  EXPECT_THAT(html, HasSubstr(absl::StrCat("Fig. 3.8, rebuilt from run ", run)));
  EXPECT_THAT(html, Not(HasSubstr("<script")));
  const std::string md = ReadFile(out + "/soft_limb.md");
  EXPECT_THAT(md, HasSubstr(absl::StrCat("Figure: Fig. 3.7 rebuilt from run ", run)));
  EXPECT_THAT(md, HasSubstr(absl::StrCat("Figure: Fig. 3.8 rebuilt from run ", run)));
}

TEST_F(Chapter3ReportTest, SoftLimbPartialDataBecomesNotes) {
  // Grid without trajectories: Fig. 3.7 without paths; limb/hw/1 lacks its
  // mean time and is left out of Fig. 3.8.
  const std::string run =
      AddRun("soft_limb_safety_filter_quick", 1, RunStatus::kFinished,
             {{"limb/hw/0/eps2", 0.0}, {"limb/hw/0/mean_time_to_unsafe_s", 3.0},
              {"limb/hw/1/eps2", 30.0}});
  ASSERT_TRUE(store_->PutArtifact(run, "limb_value_grid.csv", "text/csv", GridCsv()).ok());
  for (int k = 0; k < 2; ++k) {
    ASSERT_TRUE(store_
                    ->PutTrajectory(run, LimbTrajectory(absl::StrCat("limb/hw/", k), kHwX, kHwY,
                                                        kHwValues[0]))
                    .ok());
  }
  auto r = RenderChapter3Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(PathsWithStroke(r->fig_3_7_svg, report::kLimbUnfilteredColour).empty());
  EXPECT_EQ(PathsWithStroke(r->fig_3_7_svg, report::kLimbCircleColour).size(), 1u);
  EXPECT_EQ(CountOf(r->fig_3_8_svg, "width=\"460\" height=\"300\" viewBox"), 1u);
  EXPECT_THAT(r->soft_limb_md, HasSubstr("trajectory limb/unfiltered not stored: not drawn"));
  EXPECT_THAT(r->soft_limb_md,
              HasSubstr("trajectory limb/hw/1 left out: no limb/hw/1/mean_time_to_unsafe_s"));
  EXPECT_EQ(CheckMarkup(r->index_html), "");

  // A grid that is not one: a note, no figure, nothing written.
  const std::string bad = AddRun("soft_limb_safety_filter_quick", 1, RunStatus::kFinished, {});
  ASSERT_TRUE(store_
                  ->PutArtifact(bad, "limb_value_grid.csv", "text/csv",
                                "theta_x_deg,theta_y_deg,value\n0,0,1\n5,0,1\n0,5,1\n")
                  .ok());
  r = RenderChapter3Report(*store_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_THAT(r->soft_limb_md,
              HasSubstr(absl::StrCat("Fig. 3.7 of run ", bad, " not rebuilt from its data")));
  EXPECT_THAT(r->soft_limb_md, HasSubstr("limb_value_grid.csv"));
  EXPECT_TRUE(r->fig_3_7_svg.empty());
  EXPECT_TRUE(r->fig_3_8_svg.empty());  // the newer run has no hw trajectories
  const std::string out = dir_.File("report");
  ASSERT_TRUE(WriteChapter3Report(*store_, out).ok());
  EXPECT_FALSE(std::filesystem::exists(out + "/fig_3_7.svg"));
}

TEST(Chapter3ReportOptionsTest, RejectsBadDigits) {
  Chapter3ReportOptions o;
  o.rate_digits = 9;
  const absl::Status s = ValidateChapter3ReportOptions(o);
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("Chapter3ReportOptions.rate_digits"));
}

TEST_F(Chapter3ReportTest, CliChapterFlag) {
#ifndef COSAFE_CLI_BINARY
  GTEST_SKIP() << "COSAFE_CLI_BINARY not defined (the cosafe binary is not built)";
#else
  FillTable31();
  const std::string out = dir_.File("cli_report");
  ASSERT_EQ(RunChapterCli(3, out), 0) << ReadFile(dir_.File("err.txt"));
  EXPECT_EQ(ReadFile(dir_.File("out.txt")), out + "/index.html\n");
  EXPECT_THAT(ReadFile(out + "/table_3_1.md"), HasSubstr("): holds"));
  EXPECT_TRUE(std::filesystem::exists(out + "/fig_3_5.svg"));
  // Usage errors: neither RUN nor --chapter; both; another chapter.
  EXPECT_EQ(RunCli(dir_, absl::StrCat("report -o '", out, "' --db '", db_path(), "'")), 2);
  EXPECT_THAT(ReadFile(dir_.File("err.txt")), HasSubstr("RUN is required"));
  EXPECT_EQ(RunCli(dir_, absl::StrCat("report abcdef0123 --chapter 3 -o '", out, "' --db '",
                                      db_path(), "'")),
            2);
  EXPECT_THAT(ReadFile(dir_.File("err.txt")), HasSubstr("exclusive"));
  EXPECT_EQ(RunChapterCli(4, out), 2);
#endif
}

}  // namespace
}  // namespace cosafe::cli
