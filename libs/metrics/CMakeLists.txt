file(GLOB COSAFE_METRICS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(metrics SOURCES ${COSAFE_METRICS_SOURCES} DEPS cosafe::core Eigen3::Eigen)
# sqrt without errno so the DTW inner loop vectorises (inputs are checked
# finite and non-negative under the root).
set_source_files_properties(dtw.cc PROPERTIES COMPILE_OPTIONS -fno-math-errno)
