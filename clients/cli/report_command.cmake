# cosafe_report_command (alias cosafe::report_command): `cosafe report RUN
# -o DIR` as a library (report_command.{h,cc}), so the CLI and its test link
# the same code. Included by clients/cli/CMakeLists.txt and by
# tests/clients/report/CMakeLists.txt; safe to include more than once.
#
# cosafe_chapter2_report (alias cosafe::chapter2_report): `cosafe report
# --chapter 2` (chapter2_report.{h,cc}) and the co-safe pieces the run
# report and `cosafe run` share with it.
#
# cosafe_chapter_report_common (alias cosafe::chapter_report_common): what
# --chapter 2 and --chapter 3 share (chapter_report_common.{h,cc}: run
# selection, mean ± std cells, the markdown table, the section writer).
# Linked by cosafe_chapter2_report here and by cosafe_chapter3_report
# (defined in clients/cli/CMakeLists.txt before this file is included).
include_guard(GLOBAL)
add_library(cosafe_chapter_report_common STATIC
  ${CMAKE_CURRENT_LIST_DIR}/chapter_report_common.cc)
add_library(cosafe::chapter_report_common ALIAS cosafe_chapter_report_common)
target_include_directories(cosafe_chapter_report_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cosafe_chapter_report_common PUBLIC cosafe::report cosafe::metrics_reader
  cosafe::metrics cosafe::store cosafe::core absl::status absl::statusor absl::strings)
cosafe_warnings(cosafe_chapter_report_common)
if(TARGET cosafe_chapter3_report)
  target_link_libraries(cosafe_chapter3_report PUBLIC cosafe::chapter_report_common)
endif()

add_library(cosafe_chapter2_report STATIC ${CMAKE_CURRENT_LIST_DIR}/chapter2_report.cc)
add_library(cosafe::chapter2_report ALIAS cosafe_chapter2_report)
target_include_directories(cosafe_chapter2_report PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(cosafe_chapter2_report PUBLIC cosafe::chapter_report_common
  cosafe::report cosafe::metrics_reader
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
