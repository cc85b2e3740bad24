# The limb emulator: option checks (unit) and the protocol end to end over
# the pty from the host side (integration, real time, ~25 s), plus the
# cosafe-limb-emulator binary.
if(TARGET cosafe::limb_emulator)
  cosafe_test_dir(DEPS cosafe::limb_emulator cosafe::limb_protocol cosafe::sim cosafe::core)
  if(TARGET clients_limb_emulator_limb_emulator_cli_integration_test)
    target_compile_definitions(clients_limb_emulator_limb_emulator_cli_integration_test PRIVATE
      COSAFE_LIMB_EMULATOR_BINARY="$<TARGET_FILE:cosafe-limb-emulator>")
    add_dependencies(clients_limb_emulator_limb_emulator_cli_integration_test cosafe-limb-emulator)
  endif()
endif()
