// Logging facade over spdlog. Libraries log through these macros only, so a
// service can redirect or silence them in one place (SetLogLevel) and the
// algorithms never depend on a particular sink.
#pragma once

#include "absl/strings/string_view.h"

#include "absl/status/status.h"
#include "spdlog/spdlog.h"

namespace cosafe::core {

// The process-wide cosafe logger (stderr, colour when a terminal).
spdlog::logger& Logger();

// Sets the level by name: trace, debug, info, warn, error, critical, off.
// Unknown names are InvalidArgument.
absl::Status SetLogLevel(absl::string_view level);

}  // namespace cosafe::core

#define COSAFE_LOG_DEBUG(...) ::cosafe::core::Logger().debug(__VA_ARGS__)
#define COSAFE_LOG_INFO(...) ::cosafe::core::Logger().info(__VA_ARGS__)
#define COSAFE_LOG_WARN(...) ::cosafe::core::Logger().warn(__VA_ARGS__)
#define COSAFE_LOG_ERROR(...) ::cosafe::core::Logger().error(__VA_ARGS__)
