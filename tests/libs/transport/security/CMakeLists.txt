# DDS Security (docs/DDS_SECURITY.md): dds_security_test.cc compiled once per
# DDS vendor. Every binary creates DDS participants, so each runs inside
# ../shared/tools/netns-run (NETNS). The credentials are made at test time by
# deploy/security/make-dds-security.sh (openssl) in a temporary directory.
set(vendors)
if(TARGET cosafe_transport_fastdds)
  list(APPEND vendors fastdds)
endif()
if(TARGET cosafe_transport_cyclonedds)
  list(APPEND vendors cyclonedds)
endif()
# Cyclone DDS 0.10 allows one DDS Security identity per domain and process,
# so the other participants of a scenario run in dds_security_peer processes
# (started by the test, inside its namespace).
foreach(vendor ${vendors})
  string(TOUPPER ${vendor} upper)
  set(peer cosafe_dds_security_peer_${vendor})
  add_executable(${peer} dds_security_peer.cc)
  target_link_libraries(${peer} PRIVATE cosafe::transport_${vendor} cosafe::transport cosafe::core)
  target_compile_definitions(${peer} PRIVATE
    COSAFE_SECURITY_BACKEND="${vendor}" COSAFE_SECURITY_${upper}=1)
  cosafe_warnings(${peer})

  set(name libs_transport_security_${vendor}_security_test)
  cosafe_test(${name} SOURCES dds_security_test.cc
    DEPS cosafe::transport_${vendor} cosafe::transport cosafe::core
    LABELS unit NETNS TIMEOUT 300)
  target_compile_definitions(${name} PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_SECURITY_BACKEND="${vendor}"
    COSAFE_SECURITY_${upper}=1
    COSAFE_SECURITY_PEER="$<TARGET_FILE:${peer}>")
  add_dependencies(${name} ${peer})
endforeach()

# The real limb gateway with DDS Security (Cyclone DDS) against the firmware
# emulator: nothing from an unauthenticated source is applied.
if(TARGET cosafe_transport_cyclonedds AND TARGET cosafe::limb_gateway_service
   AND TARGET cosafe::limb_emulator)
  set(name libs_transport_security_limb_gateway_security_test)
  cosafe_test(${name} SOURCES limb_gateway_security_test.cc
    DEPS cosafe::limb_gateway_service cosafe::limb_emulator cosafe::safety cosafe::sim
         cosafe::transport_cyclonedds cosafe::transport cosafe::core
    LABELS integration NETNS TIMEOUT 300)
  target_compile_definitions(${name} PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_SECURITY_PEER="$<TARGET_FILE:cosafe_dds_security_peer_cyclonedds>")
  add_dependencies(${name} cosafe_dds_security_peer_cyclonedds)
endif()

# A network partition between the limb gateway and its command source
# (issue 9): a veth pair into a second namespace, Fast DDS over it.
if(TARGET cosafe_transport_fastdds AND TARGET cosafe::limb_gateway_service
   AND TARGET cosafe::limb_emulator)
  set(name libs_transport_security_limb_partition_fault_test)
  cosafe_test(${name} SOURCES limb_partition_fault_test.cc
    DEPS cosafe::limb_gateway_service cosafe::limb_emulator cosafe::safety cosafe::sim
         cosafe::transport_fastdds cosafe::transport cosafe::core
    LABELS integration NETNS TIMEOUT 300)
  target_compile_definitions(${name} PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_SECURITY_PEER="$<TARGET_FILE:cosafe_dds_security_peer_fastdds>")
  add_dependencies(${name} cosafe_dds_security_peer_fastdds)
  set_tests_properties(${name} PROPERTIES RUN_SERIAL TRUE)  # it measures a 200 ms timeout
endif()

# The service binaries' --dds-security flags.
if(TARGET cosafe-safety-filter AND TARGET cosafe-limb-gateway)
  set(name libs_transport_security_service_flags_security_test)
  cosafe_test(${name} SOURCES service_flags_security_test.cc
    DEPS cosafe::core absl::strings absl::time
    LABELS integration NETNS TIMEOUT 300)
  target_compile_definitions(${name} PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_SECURITY_PEER=""
    COSAFE_SAFETY_FILTER_BIN="$<TARGET_FILE:cosafe-safety-filter>"
    COSAFE_LIMB_GATEWAY_BIN="$<TARGET_FILE:cosafe-limb-gateway>")
  add_dependencies(${name} cosafe-safety-filter cosafe-limb-gateway)
endif()
