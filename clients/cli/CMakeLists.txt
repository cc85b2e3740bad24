# The cosafe CLI (main.cc) and its library (the query commands, table
# formatting, the progress bar) that the tests link. The query commands read
# through cosafe::metrics_reader (a local store or a remote one, --server).
find_package(CLI11 REQUIRED)

cosafe_library(cli_lib SOURCES query_commands.cc table.cc progress_bar.cc
  DEPS cosafe::metrics_reader cosafe::store cosafe::core absl::status absl::statusor absl::strings absl::str_format)

# `cosafe report --chapter 3` (chapter3_report.{h,cc}): the thesis's ch. 3
# tables and figures from the metrics store.
cosafe_library(chapter3_report SOURCES chapter3_report.cc
  DEPS cosafe::metrics_reader cosafe::report cosafe::experiment cosafe::metrics cosafe::store
    cosafe::core absl::status absl::statusor absl::strings)

# `cosafe report` (report_command.{h,cc}) defines cosafe_report_command;
# `cosafe run` (run_command.{h,cc}) links the services named by
# COSAFE_CLI_RUN_DEPS, which run_command.cmake may set.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/report_command.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/report_command.cmake)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/run_command.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/run_command.cmake)
endif()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/run_command.cc AND TARGET cosafe_report_command)
  add_executable(cosafe main.cc run_command.cc remote_commands.cc)
  target_link_libraries(cosafe PRIVATE cosafe::cli_lib cosafe_report_command
    cosafe::chapter3_report
    ${COSAFE_CLI_RUN_DEPS} cosafe::grpc_proto cosafe::service_grpc gRPC::grpc++ cosafe::store
    cosafe::core CLI11::CLI11)
  target_compile_definitions(cosafe PRIVATE COSAFE_VERSION="${PROJECT_VERSION}")
  cosafe_warnings(cosafe)
else()
  message(STATUS "cosafe CLI: run_command.cc or report_command.cmake missing; "
                 "only cosafe_cli_lib is built")
endif()
