# Unit tests of the CLI library (named like cosafe_test_dir would).
foreach(t query_commands_test progress_bar_test table_test)
  cosafe_test(clients_cli_${t} SOURCES ${t}.cc DEPS cosafe::cli_lib cosafe::store cosafe::core
    LABELS unit TIMEOUT 120)
endforeach()

# The built `cosafe` binary on bad experiment files; needs the lead's
# run_command.cc (and so the cosafe target).
if(EXISTS ${PROJECT_SOURCE_DIR}/clients/cli/run_command.cc AND TARGET cosafe)
  cosafe_test(clients_cli_cli_bad_file_integration_test SOURCES cli_bad_file_integration_test.cc
    DEPS cosafe::core LABELS integration TIMEOUT 300)
  target_compile_definitions(clients_cli_cli_bad_file_integration_test PRIVATE
    COSAFE_CLI_BINARY="$<TARGET_FILE:cosafe>" COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(clients_cli_cli_bad_file_integration_test cosafe)
endif()

# The built `cosafe` binary with --db and with --server against one database
# (served in the test process by MetricsStoreGrpcServer): identical output.
if(TARGET cosafe AND TARGET cosafe::metrics_store_grpc)
  cosafe_test(clients_cli_cli_server_integration_test SOURCES cli_server_integration_test.cc
    DEPS cosafe::metrics_store_grpc cosafe::metrics_store_service cosafe::store cosafe::core
    LABELS integration TIMEOUT 300)
  target_compile_definitions(clients_cli_cli_server_integration_test PRIVATE
    COSAFE_CLI_BINARY="$<TARGET_FILE:cosafe>" COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_libraries(clients_cli_cli_server_integration_test PRIVATE cosafe::service_grpc)
  add_dependencies(clients_cli_cli_server_integration_test cosafe)
endif()

# `cosafe report --chapter 3`: the thesis's ch. 3 tables from a store (and
# the CLI flag path through the built binary when it exists).
if(TARGET cosafe::chapter3_report)
  cosafe_test(clients_cli_chapter3_report_test SOURCES chapter3_report_test.cc
    DEPS cosafe::chapter3_report cosafe::store cosafe::core LABELS unit TIMEOUT 120)
  if(TARGET cosafe)
    target_compile_definitions(clients_cli_chapter3_report_test PRIVATE
      COSAFE_CLI_BINARY="$<TARGET_FILE:cosafe>")
    add_dependencies(clients_cli_chapter3_report_test cosafe)
  endif()
endif()

# `cosafe report --chapter 2`: the thesis's ch. 2 tables and figures from a
# store of hand-made co-safe runs (and the CLI flag path when built).
if(TARGET cosafe::chapter2_report)
  cosafe_test(clients_cli_chapter2_report_test SOURCES chapter2_report_test.cc
    DEPS cosafe::chapter2_report cosafe::report_command cosafe::store cosafe::core
    LABELS unit TIMEOUT 120)
  if(TARGET cosafe)
    target_compile_definitions(clients_cli_chapter2_report_test PRIVATE
      COSAFE_CLI_BINARY="$<TARGET_FILE:cosafe>")
    add_dependencies(clients_cli_chapter2_report_test cosafe)
  endif()
endif()
