// `cosafe run` end to end, as a user runs it: the built binary on the
// quickstart's quick variant, then `cosafe runs`/`show`/`metrics` on the
// database it wrote, and the report it produced.
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/support/run_command.h"

namespace {

using ::testing::HasSubstr;

using Result = cosafe::testing::CommandResult;

Result RunCosafe(const std::string& args) {
  return cosafe::testing::RunCommand(std::string(COSAFE_BINARY) + " " + args);
}

TEST(CosafeRunSystemTest, QuickVariantRunsAndTheQueryCommandsSeeIt) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("cosafe_run_system_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const std::string db = (dir / "runs" / "cosafe.db").string();
  const std::string report = (dir / "report").string();
  const Result run = RunCosafe(std::string("run ") + COSAFE_SOURCE_DIR +
                         "/examples/quickstart.yaml --variant quick --set budget.total_steps=2000"
                         " --set output.value_grid=31 --db " + db + " --report-dir " + report);
  std::fprintf(stderr, "%s\n", run.output.c_str());
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_THAT(run.output, HasSubstr("pi_filter"));
  EXPECT_THAT(run.output, HasSubstr("run id: "));
  EXPECT_TRUE(std::filesystem::exists(report + "/index.html"));

  cosafe::store::StoreOptions read_only;
  read_only.read_only = true;
  auto store = cosafe::store::MetricsStore::Open(db, read_only);
  ASSERT_TRUE(store.ok()) << store.status();
  auto runs = (*store)->ListRuns();
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 1u);
  const std::string id = (*runs)[0].run_id;
  EXPECT_EQ((*runs)[0].status, cosafe::store::RunStatus::kFinished);
  EXPECT_THAT(run.output, HasSubstr(id));

  const Result list = RunCosafe("runs --db " + db);
  EXPECT_EQ(list.exit_code, 0) << list.output;
  EXPECT_THAT(list.output, HasSubstr(id.substr(0, 12)));
  const Result show = RunCosafe("show " + id.substr(0, 8) + " --db " + db);
  EXPECT_EQ(show.exit_code, 0) << show.output;
  EXPECT_THAT(show.output, HasSubstr("budget.total_steps"));
  const Result csv = RunCosafe("metrics " + id + " --key eval/filtered/safety_rate --csv --db " + db);
  EXPECT_EQ(csv.exit_code, 0) << csv.output;
  EXPECT_THAT(csv.output, HasSubstr("eval/filtered/safety_rate,2000,"));
}

}  // namespace
