# clients/limb_firmware: the limb firmware for the Arduino UNO (ATmega328P,
# avr-gcc + avr-libc, no Arduino core) and cosafe-limb-fil, the host program
# that runs it in simavr against the SoftLimb simulator (firmware in the
# loop). The firmware is built with a custom command (the project's C/C++
# toolchain is the host's) and compiles the shared protocol and guard
# sources of libs/limb_protocol.
option(COSAFE_BUILD_LIMB_FIRMWARE "Build the limb firmware (avr-gcc) and cosafe-limb-fil (simavr)" ON)
if(NOT COSAFE_BUILD_LIMB_FIRMWARE)
  return()
endif()
find_program(COSAFE_AVR_GCC avr-gcc)
find_program(COSAFE_AVR_OBJCOPY avr-objcopy)
find_program(COSAFE_AVR_SIZE avr-size)
if(NOT COSAFE_AVR_GCC OR NOT COSAFE_AVR_OBJCOPY OR NOT COSAFE_AVR_SIZE)
  message(FATAL_ERROR "clients/limb_firmware needs avr-gcc, avr-objcopy and avr-size "
    "(packages gcc-avr, binutils-avr, avr-libc): run tools/setup.sh "
    "(or configure with -DCOSAFE_BUILD_LIMB_FIRMWARE=OFF)")
endif()

set(LIMB_FW_FLASH_LIMIT 32256 CACHE STRING "Flash bytes the firmware may use (32 KiB minus the 512-byte Optiboot)")
set(LIMB_FW_RAM_LIMIT 1800 CACHE STRING "RAM bytes (.data + .bss + .noinit) the firmware may use (of 2048; the rest is stack)")

set(LIMB_FW_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/main.c
  ${CMAKE_CURRENT_SOURCE_DIR}/bend_sensor.c
  ${CMAKE_CURRENT_SOURCE_DIR}/clock.c
  ${CMAKE_CURRENT_SOURCE_DIR}/coils.c
  ${CMAKE_CURRENT_SOURCE_DIR}/twi.c
  ${CMAKE_CURRENT_SOURCE_DIR}/uart.c
  ${PROJECT_SOURCE_DIR}/libs/limb_protocol/limb_protocol.c
  ${PROJECT_SOURCE_DIR}/libs/limb_protocol/limb_guard.c)
file(GLOB LIMB_FW_HEADERS ${CMAKE_CURRENT_SOURCE_DIR}/*.h ${PROJECT_SOURCE_DIR}/libs/limb_protocol/*.h)

set(LIMB_FW_FLAGS -mmcu=atmega328p -DF_CPU=16000000UL -Os -std=c99 -Wall -Wextra
  -ffunction-sections -fdata-sections -I${PROJECT_SOURCE_DIR})
if(COSAFE_WERROR)
  list(APPEND LIMB_FW_FLAGS -Werror)
endif()

# limb_firmware_elf(NAME [ALL] [DEFINES ...]): NAME.elf, NAME.hex and the
# size check NAME.size.txt, behind a custom target NAME.
function(limb_firmware_elf name)
  cmake_parse_arguments(ARG "ALL" "" "DEFINES" ${ARGN})
  set(elf ${CMAKE_CURRENT_BINARY_DIR}/${name}.elf)
  set(hex ${CMAKE_CURRENT_BINARY_DIR}/${name}.hex)
  set(size ${CMAKE_CURRENT_BINARY_DIR}/${name}.size.txt)
  set(defines)
  foreach(d ${ARG_DEFINES})
    list(APPEND defines -D${d})
  endforeach()
  add_custom_command(OUTPUT ${elf}
    COMMAND ${COSAFE_AVR_GCC} ${LIMB_FW_FLAGS} ${defines} -Wl,--gc-sections -o ${elf} ${LIMB_FW_SOURCES}
    DEPENDS ${LIMB_FW_SOURCES} ${LIMB_FW_HEADERS}
    COMMENT "avr-gcc: ${name}.elf (ATmega328P, 16 MHz)"
    VERBATIM)
  add_custom_command(OUTPUT ${hex}
    COMMAND ${COSAFE_AVR_OBJCOPY} -O ihex -R .eeprom ${elf} ${hex}
    DEPENDS ${elf}
    VERBATIM)
  add_custom_command(OUTPUT ${size}
    COMMAND ${CMAKE_COMMAND} -DAVR_SIZE=${COSAFE_AVR_SIZE} -DELF=${elf} -DOUT=${size} -DNAME=${name}
      -DFLASH_LIMIT=${LIMB_FW_FLASH_LIMIT} -DRAM_LIMIT=${LIMB_FW_RAM_LIMIT}
      -P ${CMAKE_CURRENT_SOURCE_DIR}/check_size.cmake
    DEPENDS ${elf} ${CMAKE_CURRENT_SOURCE_DIR}/check_size.cmake
    COMMENT "avr-size: ${name}.elf flash and RAM"
    VERBATIM)
  if(ARG_ALL)
    add_custom_target(${name} ALL DEPENDS ${elf} ${hex} ${size})
  else()
    add_custom_target(${name} DEPENDS ${elf} ${hex} ${size})
  endif()
endfunction()

limb_firmware_elf(limb_firmware ALL)
# Test build only (not flashed): a COMMAND with up duty 777 hangs the main
# loop, so the firmware-in-the-loop test can watch the watchdog reset.
limb_firmware_elf(limb_firmware_hang_test DEFINES LIMB_FW_TEST_HANG_DUTY=777)
set(COSAFE_LIMB_FIRMWARE_HANG_ELF ${CMAKE_CURRENT_BINARY_DIR}/limb_firmware_hang_test.elf
  CACHE INTERNAL "Path of the limb firmware test build that hangs on command")
set(COSAFE_LIMB_FIRMWARE_ELF ${CMAKE_CURRENT_BINARY_DIR}/limb_firmware.elf CACHE INTERNAL "Path of the built limb firmware ELF")

# cosafe-limb-fil: simavr (pkg-config simavr, else the Debian library paths).
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(SIMAVR QUIET IMPORTED_TARGET simavr)
endif()
add_executable(cosafe-limb-fil
  fil/fil_main.cc fil/ads_emulator.cc fil/coil_readback.cc fil/pty_bridge.cc)
target_include_directories(cosafe-limb-fil PRIVATE ${PROJECT_SOURCE_DIR})
if(TARGET PkgConfig::SIMAVR)
  target_link_libraries(cosafe-limb-fil PRIVATE PkgConfig::SIMAVR)
  target_include_directories(cosafe-limb-fil SYSTEM PRIVATE ${SIMAVR_INCLUDE_DIRS})
else()
  find_path(SIMAVR_INCLUDE_DIR sim_avr.h PATH_SUFFIXES simavr REQUIRED)
  find_library(SIMAVR_LIBRARY simavr REQUIRED)
  find_library(ELF_LIBRARY elf REQUIRED)
  target_include_directories(cosafe-limb-fil SYSTEM PRIVATE ${SIMAVR_INCLUDE_DIR})
  target_link_libraries(cosafe-limb-fil PRIVATE ${SIMAVR_LIBRARY} ${ELF_LIBRARY} pthread)
endif()
target_link_libraries(cosafe-limb-fil PRIVATE cosafe::sim absl::status absl::statusor absl::strings)
cosafe_warnings(cosafe-limb-fil)
add_dependencies(cosafe-limb-fil limb_firmware)
