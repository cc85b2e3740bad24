#include "libs/core/logging.h"

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
#include "spdlog/sinks/stdout_color_sinks.h"

namespace cosafe::core {

spdlog::logger& Logger() {
  static std::shared_ptr<spdlog::logger> logger = [] {
    auto sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
    auto created = std::make_shared<spdlog::logger>("cosafe", sink);
    created->set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%L%$ %v");
    return created;
  }();
  return *logger;
}

absl::Status SetLogLevel(absl::string_view level) {
  const auto parsed = spdlog::level::from_str(std::string(level.data(), level.size()));
  if (parsed == spdlog::level::off && level != "off") {
    return absl::InvalidArgumentError(absl::StrCat(
        "log level '", level, "' is not one of trace, debug, info, warn, error, critical, off"));
  }
  Logger().set_level(parsed);
  return absl::OkStatus();
}

void CheckFailed(const char* condition, const char* file, int line, const std::string& message) {
  Logger().critical("CHECK failed at {}:{}: {} {}", file, line, condition, message);
  Logger().flush();
  std::fprintf(stderr, "CHECK failed at %s:%d: %s %s\n", file, line, condition, message.c_str());
  std::abort();
}

}  // namespace cosafe::core
