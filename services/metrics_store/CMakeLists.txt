# metrics-store: the SQLite metrics store as a service (async batched writer),
# its gRPC front end (cosafe.metrics.v1.MetricsStore) and the gRPC client of
# the services' MetricsClient interface.
# cosafe::metrics_reader: the read side (MetricsReader) over a local store
# or over cosafe.metrics.v1 (metrics_reader.{h,cc}); what the CLI's query
# commands and `cosafe report` read through. Needs only the store and the
# gRPC stubs, not the services.
if(TARGET cosafe::grpc_proto)
  cosafe_library(metrics_reader
    SOURCES metrics_reader.cc
    DEPS cosafe::store cosafe::core cosafe::grpc_proto cosafe::service_grpc gRPC::grpc++
         absl::status absl::statusor absl::strings)
endif()

if(NOT TARGET cosafe::service_common)
  message(STATUS "services: common not built yet; skipping metrics_store")
  return()
endif()
cosafe_library(metrics_store_service
  SOURCES metrics_store_service.cc
  DEPS cosafe::store cosafe::core cosafe::service_common absl::status absl::statusor
       absl::synchronization)

cosafe_library(metrics_store_grpc
  SOURCES metrics_store_grpc.cc grpc_metrics_client.cc
  DEPS cosafe::metrics_store_service cosafe::store cosafe::core cosafe::grpc_proto
       cosafe::service_grpc gRPC::grpc++ gRPC::grpc++_reflection absl::status absl::statusor absl::synchronization)

find_package(CLI11 REQUIRED)
add_executable(cosafe-metrics-store main.cc)
target_link_libraries(cosafe-metrics-store PRIVATE cosafe::metrics_store_grpc CLI11::CLI11)
cosafe_warnings(cosafe-metrics-store)
