# The "cyclonedds" transport backend (Cyclone DDS 0.10 C API).
# C types are generated from idl/cosafe.idl by idlc at build time and
# compiled once into cosafe_cyclonedds_types (generated C: no project
# warning flags; its header is included as a system header).
find_package(CycloneDDS REQUIRED)

idlc_generate(TARGET cosafe_cyclonedds_idl
  FILES ${PROJECT_SOURCE_DIR}/idl/cosafe.idl
  WARNINGS no-implicit-extensibility)

add_library(cosafe_cyclonedds_types STATIC ${CMAKE_CURRENT_BINARY_DIR}/cosafe.c)
add_dependencies(cosafe_cyclonedds_types cosafe_cyclonedds_idl_generate)
target_include_directories(cosafe_cyclonedds_types SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(cosafe_cyclonedds_types PUBLIC CycloneDDS::ddsc)

cosafe_library(transport_cyclonedds
  SOURCES cyclonedds_bus.cc cyclonedds_domain.cc cyclonedds_security.cc cyclonedds_wire.cc
  DEPS cosafe::transport cosafe::core cosafe_cyclonedds_types absl::status absl::statusor
       absl::strings absl::time Threads::Threads)

# DDS Security plugins (libdds_security_{auth,ac,crypto}.so): Debian ships
# them in a private folder beside libddsc, off the loader path, so the
# backend names them by absolute path (cyclonedds_security.h).
find_library(COSAFE_CYCLONEDDS_SECURITY_AUTH dds_security_auth
  PATH_SUFFIXES libddsc0debian ${CMAKE_LIBRARY_ARCHITECTURE}/libddsc0debian)
if(COSAFE_CYCLONEDDS_SECURITY_AUTH)
  get_filename_component(cyclone_security_libdir ${COSAFE_CYCLONEDDS_SECURITY_AUTH} DIRECTORY)
  target_compile_definitions(cosafe_transport_cyclonedds PRIVATE
    COSAFE_CYCLONEDDS_SECURITY_LIBDIR="${cyclone_security_libdir}")
else()
  message(STATUS "Cyclone DDS Security plugins not found; the loader path must hold them")
endif()
