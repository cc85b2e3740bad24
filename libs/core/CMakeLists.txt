cosafe_library(core
  SOURCES status.cc logging.cc random.cc validate.cc
  DEPS absl::status absl::statusor absl::strings spdlog::spdlog fmt::fmt)
