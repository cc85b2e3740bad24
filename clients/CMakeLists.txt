# Clients: the cosafe CLI (C++), the Python client, the limb firmware
# (avr-gcc; with its simavr firmware-in-the-loop host) and the limb emulator.
foreach(client cli python limb_firmware limb_emulator)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${client}/CMakeLists.txt)
    add_subdirectory(${client})
  endif()
endforeach()
