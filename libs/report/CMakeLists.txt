# libs/report: the experiment report (issue 4): SVG charts (line charts,
# x-y plots, heat maps with marching-squares contours) and a self-contained
# HTML page. Pure: no SQLite, DDS or gRPC.
file(GLOB COSAFE_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(report SOURCES ${COSAFE_REPORT_SOURCES}
  DEPS cosafe::core Eigen3::Eigen absl::status absl::statusor absl::strings)
