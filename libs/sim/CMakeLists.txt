file(GLOB COSAFE_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(sim SOURCES ${COSAFE_SIM_SOURCES} DEPS cosafe::core cosafe::safety Eigen3::Eigen)
