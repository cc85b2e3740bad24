# Prints the firmware's flash and RAM use (avr-size -C) and fails the build
# when either exceeds its limit. Arguments: AVR_SIZE, ELF, OUT, FLASH_LIMIT,
# RAM_LIMIT, NAME.
execute_process(COMMAND ${AVR_SIZE} -C --mcu=atmega328p ${ELF}
  OUTPUT_VARIABLE report RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "avr-size failed on ${ELF}")
endif()
string(REGEX MATCH "Program: +([0-9]+) bytes" _ "${report}")
set(flash ${CMAKE_MATCH_1})
string(REGEX MATCH "Data: +([0-9]+) bytes" _ "${report}")
set(ram ${CMAKE_MATCH_1})
if(flash STREQUAL "" OR ram STREQUAL "")
  message(FATAL_ERROR "cannot parse avr-size output:\n${report}")
endif()
set(summary "${NAME}: flash ${flash} / ${FLASH_LIMIT} bytes, RAM (data+bss+noinit) ${ram} / ${RAM_LIMIT} bytes")
message(STATUS "${summary}")
if(flash GREATER FLASH_LIMIT)
  message(FATAL_ERROR "${NAME}: flash ${flash} bytes exceeds ${FLASH_LIMIT}")
endif()
if(ram GREATER RAM_LIMIT)
  message(FATAL_ERROR "${NAME}: RAM ${ram} bytes exceeds ${RAM_LIMIT}")
endif()
file(WRITE ${OUT} "${report}\n${summary}\n")
