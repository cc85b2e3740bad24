// The lab deployment of the limb gateway (deploy/limb, docs/LIMB.md): the
// udev rule gives the Arduino UNO its stable name, the systemd unit runs the
// gateway with the config file, and the gateway's CLI11 accepts that file:
// every key is one of its long flags (CLI11 silently ignores unknown keys),
// and a start with it fails only for the lab-only critic database, not in
// the config parser (CLI11's parse errors exit with 100..114, a failed
// start with 1). The negative controls show that a bad value, a missing
// required key and the missing file are told apart from that. No network:
// the gateway fails before it binds, and --listen is 127.0.0.1:0 anyway.
#include <sys/wait.h>
#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "gtest/gtest.h"

namespace {

namespace fs = std::filesystem;

const fs::path kLimbDir = fs::path(COSAFE_SOURCE_DIR) / "deploy" / "limb";

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r") - b + 1);
}

bool IsBlankOrComment(const std::string& line, const std::string& comment_chars) {
  const std::string t = Trim(line);
  return t.empty() || comment_chars.find(t[0]) != std::string::npos;
}

struct RunResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs the gateway binary with `args` and collects its output and exit code.
RunResult RunGateway(const std::vector<std::string>& args) {
  RunResult r;
  int fds[2];
  if (pipe(fds) != 0) return r;
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    dup2(fds[1], STDERR_FILENO);
    close(fds[0]);
    close(fds[1]);
    std::vector<std::string> all = {COSAFE_LIMB_GATEWAY_BINARY};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(fds[1]);
  char buf[1024];
  ssize_t n = 0;
  while ((n = read(fds[0], buf, sizeof(buf))) > 0) r.output.append(buf, static_cast<size_t>(n));
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// key -> value of the config file (`key = value`, '#' / ';' comments).
std::map<std::string, std::string> ConfigEntries(const std::string& text) {
  std::map<std::string, std::string> entries;
  for (const std::string& line : Lines(text)) {
    if (IsBlankOrComment(line, "#;")) continue;
    const size_t eq = line.find('=');
    EXPECT_NE(eq, std::string::npos) << "not key = value: " << line;
    if (eq == std::string::npos) continue;
    const std::string key = Trim(line.substr(0, eq));
    EXPECT_EQ(entries.count(key), 0u) << "key twice: " << key;
    entries[key] = Trim(line.substr(eq + 1));
  }
  return entries;
}

// A udev rule line as (key, operator, value) triples; false when some part
// of the line is not `KEY op "value"` (comma separated).
bool ParseUdevLine(const std::string& line,
                   std::vector<std::tuple<std::string, std::string, std::string>>* out) {
  static const std::regex kItem(
      R"re(\s*([A-Za-z_]+(\{[A-Za-z0-9_]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*)re");
  std::string rest = line;
  while (!rest.empty()) {
    const size_t comma = rest.find(',');
    const std::string item = rest.substr(0, comma);
    std::smatch m;
    if (!std::regex_match(item, m, kItem)) return false;
    out->emplace_back(m[1].str(), m[3].str(), m[4].str());
    rest = comma == std::string::npos ? "" : rest.substr(comma + 1);
  }
  return !out->empty();
}

TEST(LimbDeployTest, UdevRuleNamesTheUnoCosafeLimb0ForDialout) {
  const std::string text = ReadFile(kLimbDir / "99-cosafe-limb.rules");
  ASSERT_FALSE(text.empty());
  std::set<std::string> products;
  int rules = 0;
  bool ch340_commented = false;
  for (const std::string& line : Lines(text)) {
    if (IsBlankOrComment(line, "#")) {
      if (line.find("ATTRS{idVendor}==\"1a86\"") != std::string::npos &&
          line.find("ATTRS{idProduct}==\"7523\"") != std::string::npos &&
          line.find("SYMLINK+=\"cosafe-limb0\"") != std::string::npos) {
        ch340_commented = true;
      }
      continue;
    }
    ++rules;
    std::vector<std::tuple<std::string, std::string, std::string>> items;
    ASSERT_TRUE(ParseUdevLine(line, &items)) << "does not parse: " << line;
    std::map<std::string, std::pair<std::string, std::string>> by_key;
    for (const auto& [key, op, value] : items) {
      EXPECT_EQ(by_key.count(key), 0u) << key << " twice in: " << line;
      by_key[key] = {op, value};
    }
    using OpValue = std::pair<std::string, std::string>;
    EXPECT_EQ(by_key["SUBSYSTEM"], OpValue("==", "tty")) << line;
    EXPECT_EQ(by_key["ATTRS{idVendor}"], OpValue("==", "2341")) << line;
    ASSERT_EQ(by_key["ATTRS{idProduct}"].first, "==") << line;
    products.insert(by_key["ATTRS{idProduct}"].second);
    EXPECT_EQ(by_key["SYMLINK"], OpValue("+=", "cosafe-limb0")) << line;
    EXPECT_EQ(by_key["GROUP"], OpValue("=", "dialout")) << line;
    EXPECT_EQ(by_key["MODE"], OpValue("=", "0660")) << line;
    EXPECT_EQ(by_key["TAG"], OpValue("+=", "systemd")) << line;
  }
  EXPECT_EQ(rules, 2);
  EXPECT_EQ(products, (std::set<std::string>{"0043", "0001"}));
  EXPECT_TRUE(ch340_commented) << "the CH340 clone (1a86:7523) as a commented alternative";
}

TEST(LimbDeployTest, UnitRunsTheGatewayWithTheConfigAfterTheDevice) {
  const std::string text = ReadFile(kLimbDir / "cosafe-limb-gateway.service");
  ASSERT_FALSE(text.empty());
  std::map<std::string, std::multimap<std::string, std::string>> sections;
  std::string section;
  for (const std::string& line : Lines(text)) {
    if (IsBlankOrComment(line, "#;")) continue;
    const std::string t = Trim(line);
    if (t.front() == '[') {
      ASSERT_EQ(t.back(), ']') << t;
      section = t.substr(1, t.size() - 2);
      EXPECT_EQ(sections.count(section), 0u) << "section twice: " << section;
      sections[section];
      continue;
    }
    ASSERT_FALSE(section.empty()) << "key before any section: " << t;
    const size_t eq = t.find('=');
    ASSERT_NE(eq, std::string::npos) << "not Key=Value: " << t;
    sections[section].emplace(t.substr(0, eq), t.substr(eq + 1));
  }
  ASSERT_EQ(sections.size(), 3u);
  for (const char* s : {"Unit", "Service", "Install"}) ASSERT_EQ(sections.count(s), 1u) << s;

  const auto one = [&](const std::string& s, const std::string& key) {
    const auto& m = sections[s];
    EXPECT_EQ(m.count(key), 1u) << "[" << s << "] " << key;
    return m.count(key) == 0 ? std::string() : m.find(key)->second;
  };
  EXPECT_EQ(one("Service", "ExecStart"),
            "/usr/local/bin/cosafe-limb-gateway --config /etc/cosafe/limb-gateway.conf");
  EXPECT_EQ(one("Service", "User"), "cosafe");
  EXPECT_EQ(one("Service", "SupplementaryGroups"), "dialout");
  EXPECT_EQ(one("Service", "Restart"), "on-failure");
  EXPECT_EQ(one("Service", "KillSignal"), "SIGTERM");
  EXPECT_FALSE(one("Service", "TimeoutStopSec").empty());
  EXPECT_EQ(one("Service", "NoNewPrivileges"), "yes");
  EXPECT_EQ(one("Service", "ProtectSystem"), "strict");
  EXPECT_EQ(one("Service", "ReadWritePaths"), "/var/lib/cosafe");
  EXPECT_EQ(one("Service", "PrivateTmp"), "yes");
  EXPECT_EQ(one("Service", "RestrictAddressFamilies"), "AF_UNIX AF_INET AF_INET6 AF_NETLINK");
  EXPECT_EQ(sections["Service"].count("PrivateDevices"), 0u) << "would hide /dev/cosafe-limb0";
  // The device unit of /dev/cosafe-limb0 (systemd-escape: '-' -> \x2d).
  const std::string device = R"(dev-cosafe\x2dlimb0.device)";
  bool after_device = false;
  for (auto [it, end] = sections["Unit"].equal_range("After"); it != end; ++it) {
    after_device |= it->second == device;
  }
  EXPECT_TRUE(after_device) << "After=" << device;
  EXPECT_EQ(one("Install", "WantedBy"), "multi-user.target");
}

TEST(LimbDeployTest, EveryConfigKeyIsAGatewayFlag) {
  const std::map<std::string, std::string> entries =
      ConfigEntries(ReadFile(kLimbDir / "limb-gateway.conf"));
  for (const char* key : {"serial", "device-id", "listen", "critic-db", "critic-run", "metrics-db",
                          "transport", "max-duty", "activate", "allow-unfiltered-sequences"}) {
    EXPECT_EQ(entries.count(key), 1u) << key;
  }
  EXPECT_EQ(entries.at("serial"), "\"/dev/cosafe-limb0\"");
  EXPECT_EQ(entries.at("listen"), "\"127.0.0.1:50070\"");
  EXPECT_EQ(entries.at("critic-db"), "\"/var/lib/cosafe/cosafe.db\"");
  EXPECT_EQ(entries.at("metrics-db"), "\"/var/lib/cosafe/limb-sessions.db\"");
  EXPECT_EQ(entries.at("transport"), "\"inproc\"");
  EXPECT_EQ(entries.at("activate"), "false");
  EXPECT_EQ(entries.at("allow-unfiltered-sequences"), "false");

  const RunResult help = RunGateway({"--help"});
  ASSERT_EQ(help.exit_code, 0) << help.output;
  for (const auto& [key, value] : entries) {
    const std::regex flag("(^|[\\s,])--" + key + "([\\s,=]|$)");
    EXPECT_TRUE(std::regex_search(help.output, flag)) << "not a flag of the gateway: " << key;
  }
}

class LimbDeployRunTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("limb_deploy_test_" + std::to_string(static_cast<long>(getpid())));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // The lab config with `from` replaced by `to` (empty `from`: unchanged).
  fs::path Variant(const std::string& name, const std::string& from, const std::string& to) {
    std::string text = ReadFile(kLimbDir / "limb-gateway.conf");
    if (!from.empty()) {
      const size_t at = text.find(from);
      EXPECT_NE(at, std::string::npos) << from;
      if (at != std::string::npos) text.replace(at, from.size(), to);
    }
    const fs::path path = dir_ / name;
    std::ofstream(path) << text;
    return path;
  }

  // The gateway with `config`, loopback port 0 and the sessions in dir_.
  RunResult Start(const fs::path& config) {
    return RunGateway({"--config", config.string(), "--listen", "127.0.0.1:0", "--metrics-db",
                       (dir_ / "sessions.db").string()});
  }

  fs::path dir_;
};

TEST_F(LimbDeployRunTest, GatewayAcceptsTheLabConfigAndFailsOnTheMissingCriticDb) {
  if (fs::exists("/var/lib/cosafe/cosafe.db")) GTEST_SKIP() << "a lab PC: the critic db is installed";
  const RunResult r = Start(kLimbDir / "limb-gateway.conf");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("--critic-db"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("/var/lib/cosafe/cosafe.db"), std::string::npos)
      << "the critic-db key was read: " << r.output;
  std::string lower = r.output;
  for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* parse_error : {"not able to parse", "not expected", "is required", "could not convert"}) {
    EXPECT_EQ(lower.find(parse_error), std::string::npos) << parse_error << ": " << r.output;
  }
  EXPECT_FALSE(fs::exists(dir_ / "sessions.db")) << "nothing is written before Q_safe loads";
}

TEST_F(LimbDeployRunTest, ParseErrorsOfTheConfigAreNotExitCodeOne) {
  const RunResult bad_value = Start(Variant("bad_value.conf", "baud = 115200", "baud = fast"));
  EXPECT_GE(bad_value.exit_code, 100) << bad_value.output;
  EXPECT_NE(bad_value.output.find("baud"), std::string::npos) << bad_value.output;

  const RunResult no_serial =
      Start(Variant("no_serial.conf", "serial = \"/dev/cosafe-limb0\"", ""));
  EXPECT_GE(no_serial.exit_code, 100) << no_serial.output;
  EXPECT_NE(no_serial.output.find("serial"), std::string::npos) << no_serial.output;

  const RunResult no_file = Start(dir_ / "absent.conf");
  EXPECT_GE(no_file.exit_code, 100) << no_file.output;
}

}  // namespace
