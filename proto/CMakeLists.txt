# Protobuf messages (C++). Generated code lives in the build tree and is
# compiled without the project's -Werror warning set.
#
# Include convention: project code includes
#   "proto/cosafe/<area>/v1/<file>.pb.h"
# The import root for .proto files is this directory, so a .proto imports
# "cosafe/<area>/v1/<file>.proto" (the canonical names other languages see).
find_package(Protobuf REQUIRED)

set(COSAFE_PROTO_FILES
  ${CMAKE_CURRENT_SOURCE_DIR}/cosafe/checkpoint/v1/checkpoint.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/cosafe/experiment/v1/experiment.proto
)

set(COSAFE_PROTO_GEN_ROOT ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(COSAFE_PROTO_OUT ${COSAFE_PROTO_GEN_ROOT}/proto)
file(MAKE_DIRECTORY ${COSAFE_PROTO_OUT})

add_library(cosafe_proto STATIC ${COSAFE_PROTO_FILES})
add_library(cosafe::proto ALIAS cosafe_proto)
protobuf_generate(
  TARGET cosafe_proto
  LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${COSAFE_PROTO_OUT})
# gen/ for "proto/cosafe/...", gen/proto for the generated files' own includes.
target_include_directories(cosafe_proto SYSTEM PUBLIC ${COSAFE_PROTO_GEN_ROOT} ${COSAFE_PROTO_OUT})
target_link_libraries(cosafe_proto PUBLIC protobuf::libprotobuf)
set_target_properties(cosafe_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
