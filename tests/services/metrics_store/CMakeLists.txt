if(NOT TARGET cosafe::metrics_store_service)
  return()
endif()
cosafe_test_dir(DEPS cosafe::metrics_store_grpc cosafe::metrics_store_service cosafe::metrics_reader
                cosafe::grpc_proto
                cosafe::store cosafe::core)
