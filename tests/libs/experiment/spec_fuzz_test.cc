// Robustness: random mutations of examples/quickstart.yaml (fixed seed) and
// random overrides never crash and never produce anything but OK or
// InvalidArgument (exceptions would abort the test binary).
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

std::string ReadQuickstart() {
  std::ifstream in(std::string(COSAFE_EXAMPLES_DIR) + "/quickstart.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

const std::vector<std::string> kTokens = {
    "fast", "-1", "0", "1e309", "-1e309", ".nan", ".inf", "[", "]", "{", "}", "{}", "[]", "~",
    "null", "true", "no", "\"q\"", "'s'", "&a", "*a", "!!str", "? ", "- ", ": ", "#", "|", ">",
    "99999999999999999999999", "1_0", "0x10", "1e6", "-0", "sac", "dqn", "q_filter", "---", "\t",
    "environment", "dubins_car", "double_integrator", "multi_agent", "seeds", "%YAML 1.2", "<<: *a"};

std::string Mutate(std::string text, std::mt19937_64& rng) {
  auto pick = [&](size_t n) { return std::uniform_int_distribution<size_t>(0, n - 1)(rng); };
  const int rounds = 1 + static_cast<int>(pick(3));
  for (int r = 0; r < rounds; ++r) {
    std::vector<std::string> lines = absl::StrSplit(text, '\n');
    switch (pick(8)) {
      case 0:  // delete a character
        if (!text.empty()) text.erase(pick(text.size()), 1);
        break;
      case 1: {  // insert a syntax character
        static const std::string chars = ":{}[],-#&*!|>'\"\n\t 0a.%@`";
        text.insert(text.empty() ? 0 : pick(text.size()), 1, chars[pick(chars.size())]);
        break;
      }
      case 2:  // replace a character by a random byte
        if (!text.empty()) text[pick(text.size())] = static_cast<char>(pick(256));
        break;
      case 3:  // duplicate a line
        if (!lines.empty()) {
          const size_t i = pick(lines.size());
          lines.insert(lines.begin() + static_cast<std::ptrdiff_t>(i), lines[i]);
          text = absl::StrJoin(lines, "\n");
        }
        break;
      case 4:  // delete a line
        if (!lines.empty()) {
          lines.erase(lines.begin() + static_cast<std::ptrdiff_t>(pick(lines.size())));
          text = absl::StrJoin(lines, "\n");
        }
        break;
      case 5:  // swap two lines
        if (lines.size() > 1) {
          std::swap(lines[pick(lines.size())], lines[pick(lines.size())]);
          text = absl::StrJoin(lines, "\n");
        }
        break;
      case 6: {  // replace a value with a token
        if (lines.empty()) break;
        std::string& line = lines[pick(lines.size())];
        const size_t colon = line.find(": ");
        if (colon != std::string::npos) {
          line = line.substr(0, colon + 2) + kTokens[pick(kTokens.size())];
        } else {
          line += kTokens[pick(kTokens.size())];
        }
        text = absl::StrJoin(lines, "\n");
        break;
      }
      default: {  // change a line's indentation
        if (lines.empty()) break;
        std::string& line = lines[pick(lines.size())];
        if (pick(2) == 0 && line.size() >= 2 && line[0] == ' ') {
          line.erase(0, 2);
        } else {
          line.insert(0, std::string(1 + pick(4), ' '));
        }
        text = absl::StrJoin(lines, "\n");
        break;
      }
    }
  }
  return text;
}

TEST(SpecFuzzTest, ThousandMutationsOfQuickstartNeverCrash) {
  const std::string base = ReadQuickstart();
  ASSERT_FALSE(base.empty());
  ASSERT_TRUE(ParseSpecYaml(base, "quickstart.yaml").ok());
  std::mt19937_64 rng(20240611);
  int ok = 0;
  int invalid = 0;
  for (int i = 0; i < 1000; ++i) {
    const std::string text = Mutate(base, rng);
    absl::StatusOr<LoadedSpec> r = ParseSpecYaml(text, "quickstart.yaml");
    if (r.ok()) {
      ++ok;
      continue;
    }
    ++invalid;
    ASSERT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument)
        << "mutation " << i << ": " << r.status() << "\n---\n" << text;
    ASSERT_FALSE(r.status().message().empty());
    ASSERT_EQ(r.status().message().rfind("quickstart.yaml", 0), 0u)
        << "every error starts with the file name: " << r.status();
  }
  std::cout << "mutations: " << ok << " OK, " << invalid << " InvalidArgument\n";
  EXPECT_EQ(ok + invalid, 1000);
  EXPECT_GT(invalid, 100);  // the mutations do reach the error paths
  EXPECT_GT(ok, 10);        // ... and harmless ones pass
}

TEST(SpecFuzzTest, RandomOverridesNeverCrash) {
  absl::StatusOr<LoadedSpec> base = ParseSpecYaml(ReadQuickstart(), "quickstart.yaml");
  ASSERT_TRUE(base.ok()) << base.status();
  const std::vector<std::string> keys = {
      "name", "seeds", "seeds[0]", "seeds[9]", "num_envs", "environment", "environment.double_integrator.dt",
      "environment.dubins_car", "algorithm.kind", "algorithm.sac.net_arch", "algorithm.sac.net_arch[1]",
      "safety.q_filter.eps2.fixed", "safety.q_filter.eps2.alg1", "budget.stages[0]",
      "budget.stages[0].total_steps", "variants[quick].set[0]", "variants[x]", "output.report",
      "a.b", "environment..dt", "seeds[", "seeds[-1]", "seeds[x]", "[0]", "budget.stages[0]x"};
  std::mt19937_64 rng(7);
  auto pick = [&](size_t n) { return std::uniform_int_distribution<size_t>(0, n - 1)(rng); };
  for (int i = 0; i < 1000; ++i) {
    v1::ExperimentSpec spec = base->spec;
    SpecSourceMap sources = base->sources;
    const std::string& key = keys[pick(keys.size())];
    const std::string& value = kTokens[pick(kTokens.size())];
    absl::Status st = ApplyOverride(&spec, key, value, &sources);
    if (st.ok()) {
      LoadedSpec loaded{spec, sources};
      st = ValidateLoadedSpec(loaded);
    }
    ASSERT_TRUE(st.ok() || st.code() == absl::StatusCode::kInvalidArgument)
        << key << "=" << value << ": " << st;
  }
}

}  // namespace
}  // namespace cosafe::experiment
