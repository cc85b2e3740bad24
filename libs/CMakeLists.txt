# Pure libraries, in dependency order.
foreach(lib core safety sim metrics nn rl)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${lib}/CMakeLists.txt)
    add_subdirectory(${lib})
  endif()
endforeach()
