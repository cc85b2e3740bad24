# libs/experiment: the experiment specification (proto/cosafe/experiment/v1),
# its YAML loader, semantic validation and conversion to library options.
find_package(yaml-cpp REQUIRED)
file(GLOB COSAFE_EXPERIMENT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(experiment
  SOURCES ${COSAFE_EXPERIMENT_SOURCES}
  DEPS cosafe::proto cosafe::rl cosafe::sim cosafe::safety cosafe::nn cosafe::metrics cosafe::core yaml-cpp
       absl::status absl::statusor absl::strings)
