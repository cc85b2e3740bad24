# embedded: every service in one process over inproc (the default of `cosafe run`).
foreach(dep service_common env_sim_service policy_server_service safety_filter_service learner_service metrics_store_service)
  if(NOT TARGET cosafe::${dep})
    message(STATUS "services: ${dep} not built yet; skipping embedded")
    return()
  endif()
endforeach()
cosafe_library(embedded
  SOURCES embedded_cluster.cc
  DEPS cosafe::learner_service cosafe::metrics_store_service cosafe::env_sim_service
       cosafe::policy_server_service cosafe::safety_filter_service cosafe::experiment
       cosafe::env_sim_grpc cosafe::policy_server_grpc cosafe::safety_filter_grpc cosafe::run_config_proto
       cosafe::transport cosafe::core absl::status absl::statusor absl::synchronization)
