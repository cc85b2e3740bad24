# One folder per service: <name>_service.{h,cc} (the service class, a
# library target cosafe::<name>_service) plus a thin main.cc (the binary
# cosafe-<name>). A folder without a CMakeLists.txt is skipped.
foreach(svc common env_sim policy_server safety_filter metrics_store learner cluster embedded limb_gateway)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${svc}/CMakeLists.txt)
    add_subdirectory(${svc})
  endif()
endforeach()
