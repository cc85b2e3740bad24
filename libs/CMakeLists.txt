# The limb's serial protocol and firmware guard: C99, shared with the
# firmware (clients/limb_firmware), so it has its own CMakeLists.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/limb_protocol/CMakeLists.txt)
  add_subdirectory(limb_protocol)
endif()
# Pure libraries, in dependency order (a folder without sources yet is
# skipped, so a library can land header by header).
foreach(lib core safety sim metrics nn rl store transport experiment report)
  file(GLOB lib_sources ${CMAKE_CURRENT_SOURCE_DIR}/${lib}/*.cc)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${lib}/CMakeLists.txt AND lib_sources)
    add_subdirectory(${lib})
  endif()
endforeach()
