if(NOT TARGET cosafe::metrics_store_service)
  return()
endif()
cosafe_test_dir(DEPS cosafe::metrics_store_grpc cosafe::metrics_store_service cosafe::metrics_reader
                cosafe::grpc_proto
                cosafe::store cosafe::core)

# The fault test kills and restarts the cosafe-metrics-store binary; the
# load test runs alone (its latency figures need the cores).
set(fault_test services_metrics_store_metrics_store_fault_integration_test)
if(TARGET ${fault_test} AND TARGET cosafe-metrics-store)
  add_dependencies(${fault_test} cosafe-metrics-store)
  target_compile_definitions(${fault_test} PRIVATE
    COSAFE_METRICS_STORE_BIN="$<TARGET_FILE:cosafe-metrics-store>")
endif()
if(TEST services_metrics_store_metrics_store_load_integration_test)
  set_tests_properties(services_metrics_store_metrics_store_load_integration_test PROPERTIES
    RUN_SERIAL TRUE TIMEOUT 300)
endif()
