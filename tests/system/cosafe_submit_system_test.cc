// The cluster path of the CLI, end to end with real processes on
// 127.0.0.1: `cosafe-learner --listen 127.0.0.1:0` serves the Experiments
// API; `cosafe submit FILE --server ... --watch` submits the quickstart's
// quick variant and follows it to FINISHED; a learner that is down makes
// `cosafe submit` fail quickly with a clear error; SIGTERM stops the learner
// cleanly.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/support/run_command.h"

namespace {

using ::testing::HasSubstr;

using Result = cosafe::testing::CommandResult;

Result Cosafe(const std::string& args) {
  return cosafe::testing::RunCommand(std::string(COSAFE_BINARY) + " " + args);
}

TEST(CosafeSubmitSystemTest, SubmitAndWatchAgainstALearnerProcess) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("cosafe_submit_system_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string db = (dir / "cosafe.db").string();

  int out[2];
  ASSERT_EQ(pipe(out), 0);
  const pid_t learner = fork();
  ASSERT_GE(learner, 0);
  if (learner == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    close(out[1]);
    execl(COSAFE_LEARNER_BINARY, COSAFE_LEARNER_BINARY, "--listen", "127.0.0.1:0", "--db",
          db.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  close(out[1]);
  FILE* learner_out = fdopen(out[0], "r");
  ASSERT_NE(learner_out, nullptr);
  std::array<char, 512> line{};
  ASSERT_NE(fgets(line.data(), static_cast<int>(line.size()), learner_out), nullptr);
  const std::string banner(line.data());
  std::fprintf(stderr, "%s", banner.c_str());
  const size_t colon = banner.find("127.0.0.1:");
  ASSERT_NE(colon, std::string::npos) << banner;
  const int port = std::stoi(banner.substr(colon + 10));
  ASSERT_GT(port, 0);
  const std::string server = "127.0.0.1:" + std::to_string(port);

  const Result submit = Cosafe(std::string("submit ") + COSAFE_SOURCE_DIR +
                               "/examples/quickstart.yaml --variant quick"
                               " --set budget.total_steps=1200 --set safety.q_filter.eps2.fixed=1"
                               " --watch --server " + server);
  std::fprintf(stderr, "%s\n", submit.output.c_str());
  EXPECT_EQ(submit.exit_code, 0) << submit.output;
  EXPECT_THAT(submit.output, HasSubstr("RUN_STATUS_FINISHED"));

  const Result bad = Cosafe(std::string("submit ") + COSAFE_SOURCE_DIR +
                            "/examples/quickstart.yaml --set budget.total_steps=-1 --server " +
                            server);
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_THAT(bad.output, HasSubstr("total_steps"));
  const Result unknown = Cosafe("watch 0123456789abcdef0123456789abcdef --server " + server);
  EXPECT_EQ(unknown.exit_code, 1) << unknown.output;
  EXPECT_THAT(unknown.output, HasSubstr("0123456789abcdef"));

  ASSERT_EQ(kill(learner, SIGTERM), 0);
  int status = 0;
  ASSERT_EQ(waitpid(learner, &status, 0), learner);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  fclose(learner_out);

  // Nobody listens any more: a quick, clear failure.
  const auto start = std::chrono::steady_clock::now();
  const Result down = Cosafe(std::string("submit ") + COSAFE_SOURCE_DIR +
                             "/examples/quickstart.yaml --server " + server);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(down.exit_code, 1) << down.output;
  EXPECT_THAT(down.output, HasSubstr(server));
  EXPECT_LT(seconds, 10.0);
}

TEST(CosafeLearnerSystemTest, DistributedLearnerWaitingForItsServicesStopsAtOnceOnSigterm) {
  // Nothing listens on these ports: the learner waits (up to --wait-ms)
  // for its cluster; SIGTERM must end the wait at once, with exit code 0.
  int out[2];
  ASSERT_EQ(pipe(out), 0);
  const pid_t learner = fork();
  ASSERT_GE(learner, 0);
  if (learner == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    close(out[1]);
    execl(COSAFE_LEARNER_BINARY, COSAFE_LEARNER_BINARY, "--listen", "127.0.0.1:0",
          "--metrics-store", "127.0.0.1:9", "--policy-server", "127.0.0.1:9", "--safety-filter",
          "127.0.0.1:9", "--env-sim", "127.0.0.1:9", "--wait-ms", "60000",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  close(out[1]);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(kill(learner, SIGTERM), 0);
  int status = 0;
  ASSERT_EQ(waitpid(learner, &status, 0), learner);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::string output;
  std::array<char, 512> buf{};
  ssize_t n = 0;
  while ((n = read(out[0], buf.data(), buf.size())) > 0) output.append(buf.data(), static_cast<size_t>(n));
  close(out[0]);
  std::fprintf(stderr, "learner after SIGTERM (%.2f s): %s\n", seconds, output.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  EXPECT_LT(seconds, 5.0);
  EXPECT_THAT(output, HasSubstr("stopped before the cluster was reachable"));
}

}  // namespace
