cosafe_library(safety_filter_service
  SOURCES safety_filter_service.cc
  DEPS cosafe::service_common cosafe::safety cosafe::sim cosafe::transport cosafe::core
       absl::synchronization)

# cosafe::safety_filter_grpc: the SafetyFilter gRPC host (--listen mode) and
# the proto config -> SafetyFilterOptions conversion.
if(TARGET cosafe::service_grpc AND TARGET cosafe::experiment)
  cosafe_library(safety_filter_grpc
    SOURCES safety_filter_config.cc safety_filter_grpc.cc
    DEPS cosafe::safety_filter_service cosafe::service_grpc cosafe::grpc_proto cosafe::experiment
         cosafe::safety cosafe::sim cosafe::transport cosafe::core gRPC::grpc++
         absl::synchronization absl::status absl::statusor absl::strings)
endif()

if(TARGET cosafe::service_spec)
  add_executable(cosafe-safety-filter main.cc)
  target_link_libraries(cosafe-safety-filter PRIVATE cosafe::safety_filter_service
    cosafe::service_spec)
  if(TARGET cosafe::safety_filter_grpc)
    target_link_libraries(cosafe-safety-filter PRIVATE cosafe::safety_filter_grpc)
    target_compile_definitions(cosafe-safety-filter PRIVATE COSAFE_HAVE_SAFETY_FILTER_GRPC)
  endif()
  cosafe_warnings(cosafe-safety-filter)
endif()
