# The limb firmware emulator on a pseudo-terminal (limb_emulator.h): the
# library the tests and the limb gateway's tests link, and the
# cosafe-limb-emulator binary (main.cc).
if(TARGET cosafe::limb_protocol)
  find_package(Threads REQUIRED)
  find_package(CLI11 REQUIRED)
  cosafe_library(limb_emulator SOURCES limb_emulator.cc
    DEPS cosafe::limb_protocol cosafe::sim cosafe::core absl::status absl::statusor
      absl::strings Threads::Threads)
  add_executable(cosafe-limb-emulator main.cc)
  target_link_libraries(cosafe-limb-emulator PRIVATE cosafe::limb_emulator CLI11::CLI11)
  cosafe_warnings(cosafe-limb-emulator)
else()
  message(STATUS "limb emulator: cosafe::limb_protocol missing; not built")
endif()
