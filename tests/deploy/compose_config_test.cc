// docker-compose.yml, checked without a Docker engine: Debian's
// docker-compose validates it (`config -q`), and the resolved
// configuration (`config`) is checked for what the deployment promises:
// every service has a cosafe-health health check naming its gRPC service,
// env-sim is scalable (no container_name, no host port), gRPC listens on
// 0.0.0.0 inside the containers, the learner waits for healthy
// dependencies, the metrics DB lives on a named volume, the DDS profiles are
// mounted read-only and published ports bind the host's 127.0.0.1 only.
// The checks are also run on broken copies, so they can fail.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "yaml-cpp/yaml.h"

namespace {

const std::map<std::string, std::string> kHealthNames = {
    {"metrics-store", "cosafe.metrics.v1.MetricsStore"},
    {"env-sim", "cosafe.envsim.v1.EnvSim"},
    {"policy-server", "cosafe.policy.v1.PolicyServer"},
    {"safety-filter", "cosafe.safetyfilter.v1.SafetyFilter"},
    {"learner", "cosafe.experiments.v1.Experiments"},
};

std::string FindDockerCompose() {
  const char* path = std::getenv("PATH");
  std::string dirs = path != nullptr ? path : "/usr/bin:/bin";
  size_t start = 0;
  while (start <= dirs.size()) {
    const size_t end = dirs.find(':', start);
    const std::string dir = dirs.substr(start, end == std::string::npos ? end : end - start);
    const std::string candidate = (dir.empty() ? "." : dir) + "/docker-compose";
    if (access(candidate.c_str(), X_OK) == 0) return candidate;
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return "";
}

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout (stderr discarded unless merged by the command)
};

CommandResult RunCommand(const std::string& command) {
  CommandResult r;
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) return r;
  char buf[4096];
  size_t n = 0;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) r.output.append(buf, n);
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string ComposeCommand(const std::string& file, const std::string& args) {
  return "cd '" COSAFE_SOURCE_DIR "' && '" + FindDockerCompose() + "' -f '" + file + "' " + args;
}

// node[key] when node is a map, else an undefined node (yaml-cpp throws
// when indexing into a missing node).
YAML::Node At(const YAML::Node& node, const std::string& key) {
  return node.IsDefined() && node.IsMap() ? node[key] : YAML::Node(YAML::NodeType::Undefined);
}

bool Contains(const YAML::Node& sequence, const std::string& value) {
  if (!sequence.IsSequence()) return false;
  for (const YAML::Node& item : sequence) {
    if (item.IsScalar() && item.as<std::string>() == value) return true;
  }
  return false;
}

// What is wrong with a resolved compose configuration; empty when nothing.
std::vector<std::string> ComposeProblems(const YAML::Node& config) {
  std::vector<std::string> problems;
  const YAML::Node services = config["services"];
  if (!services.IsMap()) return {"no services"};
  for (const auto& [name, health] : kHealthNames) {
    const YAML::Node service = At(services, name);
    if (!service.IsMap()) {
      problems.push_back("service " + name + " is missing");
      continue;
    }
    const YAML::Node test = At(At(service, "healthcheck"), "test");
    if (!test.IsSequence() || test.size() < 3 || test[1].as<std::string>() != "cosafe-health") {
      problems.push_back(name + ": no cosafe-health healthcheck");
    } else if (!Contains(test, health)) {
      problems.push_back(name + ": healthcheck does not name " + health);
    }
    const YAML::Node command = At(service, "command");
    bool listens_everywhere = false;
    for (size_t i = 0; command.IsSequence() && i + 1 < command.size(); ++i) {
      if (command[i].as<std::string>() == "--listen") {
        listens_everywhere = command[i + 1].as<std::string>().rfind("0.0.0.0:", 0) == 0;
      }
    }
    if (!listens_everywhere) problems.push_back(name + ": gRPC must --listen 0.0.0.0:PORT");
    // A non-loopback listen is refused without TLS unless explicitly --insecure.
    if (listens_everywhere && !Contains(command, "--insecure") && !Contains(command, "--tls-cert")) {
      problems.push_back(name + ": --listen 0.0.0.0 needs --insecure (private network) or --tls-cert");
    }
    if (!At(At(service, "networks"), "cosafe").IsDefined()) {
      problems.push_back(name + ": not on the private network cosafe");
    }
    for (const YAML::Node& port : At(service, "ports")) {
      const std::string mapping = port.IsScalar() ? port.as<std::string>() : "";
      if (mapping.rfind("127.0.0.1:", 0) != 0) {
        problems.push_back(name + ": published port '" + mapping + "' is not bound to 127.0.0.1");
      }
    }
    if (name == "metrics-store") continue;
    bool profile_read_only = false;
    for (const YAML::Node& volume : At(service, "volumes")) {
      const std::string v = volume.IsScalar() ? volume.as<std::string>() : "";
      if (v.find("/deploy/dds:") != std::string::npos && v.size() > 3 &&
          v.compare(v.size() - 3, 3, ":ro") == 0) {
        profile_read_only = true;
      }
    }
    if (!profile_read_only) problems.push_back(name + ": deploy/dds not mounted read-only");
  }
  const YAML::Node env_sim = At(services, "env-sim");
  if (At(env_sim, "container_name").IsDefined()) problems.push_back("env-sim has a container_name");
  if (At(env_sim, "ports").IsDefined()) problems.push_back("env-sim publishes a host port");
  const YAML::Node depends = At(At(services, "learner"), "depends_on");
  for (const auto& [name, health] : kHealthNames) {
    if (name == "learner") continue;
    if (At(At(depends, name), "condition").as<std::string>("") != "service_healthy") {
      problems.push_back("learner does not wait for " + name + " to be healthy");
    }
  }
  bool db_on_volume = false;
  for (const YAML::Node& volume : At(At(services, "metrics-store"), "volumes")) {
    const std::string v = volume.IsScalar() ? volume.as<std::string>() : "";
    const std::string source = v.substr(0, v.find(':'));
    if (!source.empty() && source[0] != '/' && At(At(config, "volumes"), source).IsDefined()) {
      db_on_volume = true;
    }
  }
  if (!db_on_volume) problems.push_back("metrics-store has no named volume");
  return problems;
}

class ComposeConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (FindDockerCompose().empty()) {
      GTEST_SKIP() << "docker-compose is not installed (tools/setup.sh installs it)";
    }
  }
  // `docker-compose config` of the project's file, resolved once (each
  // docker-compose call takes a second or more).
  static YAML::Node Resolved() {
    static const YAML::Node resolved = [] {
      const CommandResult r =
          RunCommand(ComposeCommand("docker-compose.yml", "config 2>/dev/null"));
      EXPECT_EQ(r.exit_code, 0);
      return YAML::Load(r.output);
    }();
    return YAML::Clone(resolved);
  }
};

TEST_F(ComposeConfigTest, ConfigQuietPasses) {
  const CommandResult r = RunCommand(ComposeCommand("docker-compose.yml", "config -q 2>&1"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
}

TEST_F(ComposeConfigTest, InvalidFileIsRejected) {
  char dir_template[] = "/tmp/cosafe_compose_XXXXXX";
  ASSERT_NE(mkdtemp(dir_template), nullptr);
  const std::string file = std::string(dir_template) + "/docker-compose.yml";
  std::ofstream(file) << "services:\n  env-sim:\n    image: cosafe:latest\n    healthcheck: 5\n";
  const CommandResult r = RunCommand(ComposeCommand(file, "config -q 2>&1"));
  EXPECT_NE(r.exit_code, 0) << "docker-compose accepted a healthcheck that is not a mapping";
  std::remove(file.c_str());
  rmdir(dir_template);
}

TEST_F(ComposeConfigTest, EveryServiceIsHealthCheckedAndEnvSimScales) {
  const YAML::Node config = Resolved();
  ASSERT_TRUE(config["services"].IsMap());
  EXPECT_EQ(config["services"].size(), kHealthNames.size());
  const std::vector<std::string> problems = ComposeProblems(config);
  EXPECT_TRUE(problems.empty()) << ::testing::PrintToString(problems);
}

TEST_F(ComposeConfigTest, ChecksCatchBrokenCopies) {
  {
    YAML::Node config = Resolved();
    config["services"]["env-sim"]["container_name"] = "cosafe-env-sim";
    const auto problems = ComposeProblems(config);
    ASSERT_EQ(problems.size(), 1u) << ::testing::PrintToString(problems);
    EXPECT_EQ(problems[0], "env-sim has a container_name");
  }
  {
    YAML::Node config = Resolved();
    config["services"]["policy-server"].remove("healthcheck");
    const auto problems = ComposeProblems(config);
    ASSERT_EQ(problems.size(), 1u) << ::testing::PrintToString(problems);
    EXPECT_EQ(problems[0], "policy-server: no cosafe-health healthcheck");
  }
  {
    YAML::Node config = Resolved();
    config["services"]["learner"]["depends_on"]["safety-filter"]["condition"] = "service_started";
    const auto problems = ComposeProblems(config);
    ASSERT_EQ(problems.size(), 1u) << ::testing::PrintToString(problems);
    EXPECT_EQ(problems[0], "learner does not wait for safety-filter to be healthy");
  }
}

}  // namespace
