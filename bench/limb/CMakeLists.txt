# cosafe-limb-latency-bench: sensor-to-command latency through the limb
# gateway and its safety filter over DDS (main.cc).
if(NOT (TARGET cosafe::limb_gateway_service AND TARGET cosafe::limb_emulator
        AND TARGET cosafe::transport_fastdds AND TARGET cosafe::transport_cyclonedds
        AND TARGET cosafe::experiment))
  return()
endif()
add_executable(cosafe-limb-latency-bench main.cc)
target_link_libraries(cosafe-limb-latency-bench PRIVATE cosafe::limb_gateway_service
  cosafe::limb_emulator cosafe::transport_fastdds cosafe::transport_cyclonedds cosafe::experiment
  cosafe::nn cosafe::core CLI11::CLI11)
target_compile_definitions(cosafe-limb-latency-bench PRIVATE COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
cosafe_warnings(cosafe-limb-latency-bench)
