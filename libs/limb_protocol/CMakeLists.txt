# libs/limb_protocol: the limb serial protocol and firmware guard, C99 so the
# same sources build for the ATmega328P (avr-gcc) and the host.
add_library(cosafe_limb_protocol STATIC limb_protocol.c limb_guard.c)
add_library(cosafe::limb_protocol ALIAS cosafe_limb_protocol)
target_include_directories(cosafe_limb_protocol PUBLIC ${PROJECT_SOURCE_DIR})
set_target_properties(cosafe_limb_protocol PROPERTIES
  C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(cosafe_limb_protocol PRIVATE -Wall -Wextra -Wpedantic)
if(COSAFE_WERROR)
  target_compile_options(cosafe_limb_protocol PRIVATE -Werror)
endif()
