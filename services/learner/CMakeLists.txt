# learner: the run orchestrator (trains from the pipeline's transitions).
if(NOT TARGET cosafe::service_common)
  message(STATUS "services: common not built yet; skipping learner")
  return()
endif()
cosafe_library(learner_service
  SOURCES learner_service.cc transition_joiner.cc limb_evaluation.cc co_safe_run.cc
  DEPS cosafe::experiment cosafe::report cosafe::transport cosafe::store cosafe::rl cosafe::nn cosafe::core
       cosafe::service_common cosafe::proto absl::status absl::statusor absl::synchronization
       absl::time)

find_package(CLI11 REQUIRED)
add_executable(cosafe-learner main.cc)
target_link_libraries(cosafe-learner PRIVATE cosafe::embedded cosafe::experiments_grpc
  cosafe::distributed_learner cosafe::service_common cosafe::experiment CLI11::CLI11)
cosafe_warnings(cosafe-learner)

# The Experiments API (cosafe.experiments.v1) over the learner.
cosafe_library(experiments_grpc
  SOURCES experiments_grpc.cc
  DEPS cosafe::learner_service cosafe::grpc_proto cosafe::experiment cosafe::store
       cosafe::metrics_reader cosafe::service_grpc gRPC::grpc++ gRPC::grpc++_reflection)
