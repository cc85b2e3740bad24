# cosafe::remote_cluster: the distributed mode's ClusterControl (the
# learner configures services in other processes over gRPC), and the
# run-config -> control-plane message conversions both modes share.
if(NOT TARGET cosafe::learner_service OR NOT TARGET cosafe::service_grpc)
  return()
endif()
cosafe_library(run_config_proto
  SOURCES run_config_proto.cc
  DEPS cosafe::learner_service cosafe::grpc_proto cosafe::proto)
cosafe_library(remote_cluster
  SOURCES remote_cluster.cc
  DEPS cosafe::run_config_proto cosafe::service_grpc cosafe::grpc_proto cosafe::core
       absl::status absl::statusor absl::synchronization)
if(TARGET cosafe::metrics_reader AND TARGET cosafe::metrics_store_grpc)
  cosafe_library(distributed_learner
    SOURCES distributed_learner.cc
    DEPS cosafe::remote_cluster cosafe::learner_service cosafe::metrics_store_grpc
         cosafe::metrics_reader cosafe::core)
endif()
