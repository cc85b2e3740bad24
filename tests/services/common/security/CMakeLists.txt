# grpc_security.h: TLS, mutual TLS, bearer token, listening rule. Its own
# directory so that it links only the gRPC plumbing, not the services.
if(NOT TARGET cosafe::service_grpc)
  return()
endif()
cosafe_test(services_common_grpc_security_test
  SOURCES grpc_security_test.cc
  DEPS cosafe::service_grpc cosafe::grpc_proto
  LABELS unit)
target_compile_definitions(services_common_grpc_security_test PRIVATE
  COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
