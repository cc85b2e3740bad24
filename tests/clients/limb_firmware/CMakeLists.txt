# The limb firmware in the loop (cosafe-limb-fil running limb_firmware.elf
# in simavr, real time, over a pty), and the FIL's pin read-back.
if(TARGET cosafe-limb-fil AND TARGET cosafe::limb_protocol)
  foreach(t fil_test fil_on_time_test)
    cosafe_test(clients_limb_firmware_${t} SOURCES ${t}.cc DEPS cosafe::limb_protocol
      LABELS integration TIMEOUT 180)
    target_include_directories(clients_limb_firmware_${t} PRIVATE ${PROJECT_SOURCE_DIR})
    target_compile_definitions(clients_limb_firmware_${t} PRIVATE
      COSAFE_LIMB_FIL_BINARY="$<TARGET_FILE:cosafe-limb-fil>"
      COSAFE_LIMB_FIRMWARE_ELF="${COSAFE_LIMB_FIRMWARE_ELF}"
      COSAFE_LIMB_FIRMWARE_HANG_ELF="${COSAFE_LIMB_FIRMWARE_HANG_ELF}")
    add_dependencies(clients_limb_firmware_${t} cosafe-limb-fil limb_firmware limb_firmware_hang_test)
  endforeach()
endif()
if(TARGET cosafe-limb-fil)
  cosafe_test(clients_limb_firmware_coil_readback_test
    SOURCES coil_readback_test.cc ${PROJECT_SOURCE_DIR}/clients/limb_firmware/fil/coil_readback.cc
    LABELS unit TIMEOUT 60)
  target_include_directories(clients_limb_firmware_coil_readback_test PRIVATE ${PROJECT_SOURCE_DIR})
endif()
