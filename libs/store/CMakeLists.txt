find_package(SQLite3 REQUIRED)
file(GLOB COSAFE_STORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(store SOURCES ${COSAFE_STORE_SOURCES}
  DEPS cosafe::core SQLite::SQLite3 absl::status absl::statusor absl::strings
       absl::synchronization absl::flat_hash_map)
