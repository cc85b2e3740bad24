# cosafe_report_command (alias cosafe::report_command): `cosafe report RUN
# -o DIR` as a library (report_command.{h,cc}), so the CLI and its test link
# the same code. Included by clients/cli/CMakeLists.txt and by
# tests/clients/report/CMakeLists.txt; safe to include more than once.
include_guard(GLOBAL)
add_library(cosafe_report_command STATIC ${CMAKE_CURRENT_LIST_DIR}/report_command.cc)
add_library(cosafe::report_command ALIAS cosafe_report_command)
target_include_directories(cosafe_report_command PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cosafe_report_command PUBLIC cosafe::report cosafe::metrics_reader
  cosafe::store cosafe::core
  absl::status absl::statusor absl::strings)
cosafe_warnings(cosafe_report_command)
