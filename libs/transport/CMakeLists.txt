find_package(Threads REQUIRED)
file(GLOB COSAFE_TRANSPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(transport SOURCES ${COSAFE_TRANSPORT_SOURCES}
  DEPS cosafe::core Eigen3::Eigen absl::status absl::statusor absl::strings absl::time
  Threads::Threads)
