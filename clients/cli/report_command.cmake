# cosafe_report_command (alias cosafe::report_command): `cosafe report RUN
# -o DIR` as a library (report_command.{h,cc}), so the CLI and its test link
# the same code. Included by clients/cli/CMakeLists.txt and by
# tests/clients/report/CMakeLists.txt; safe to include more than once.
#
# cosafe_chapter2_report (alias cosafe::chapter2_report): `cosafe report
# --chapter 2` (chapter2_report.{h,cc}) and the co-safe pieces the run
# report and `cosafe run` share with it.
include_guard(GLOBAL)
add_library(cosafe_chapter2_report STATIC ${CMAKE_CURRENT_LIST_DIR}/chapter2_report.cc)
add_library(cosafe::chapter2_report ALIAS cosafe_chapter2_report)
target_include_directories(cosafe_chapter2_report PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cosafe_chapter2_report PUBLIC cosafe::report cosafe::metrics_reader
  cosafe::experiment cosafe::metrics cosafe::store cosafe::core
  absl::status absl::statusor absl::strings)
cosafe_warnings(cosafe_chapter2_report)

add_library(cosafe_report_command STATIC ${CMAKE_CURRENT_LIST_DIR}/report_command.cc)
add_library(cosafe::report_command ALIAS cosafe_report_command)
target_include_directories(cosafe_report_command PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cosafe_report_command PUBLIC cosafe::chapter2_report cosafe::report
  cosafe::metrics_reader cosafe::store cosafe::core
  absl::status absl::statusor absl::strings)
cosafe_warnings(cosafe_report_command)
