# Whole-system tests: the embedded cluster (every service in one process)
# and the cosafe binary end to end.
if(NOT TARGET cosafe::embedded)
  return()
endif()
cosafe_test(system_embedded_pipeline_system_test
  SOURCES embedded_pipeline_system_test.cc
  DEPS cosafe::embedded cosafe::experiment cosafe::store cosafe::core
  LABELS system TIMEOUT 600)
target_compile_definitions(system_embedded_pipeline_system_test PRIVATE
  COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
cosafe_test(system_quickstart_pipeline_slow_test
  SOURCES quickstart_pipeline_slow_test.cc
  DEPS cosafe::embedded cosafe::experiment cosafe::store cosafe::core
  LABELS slow TIMEOUT 900)
target_compile_definitions(system_quickstart_pipeline_slow_test PRIVATE
  COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(TARGET cosafe)
  # Every chapter 3 experiment's quick variant through tools/run-chapter3.
  cosafe_test(system_chapter3_quick_system_test
    SOURCES chapter3_quick_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS system TIMEOUT 900)
  target_compile_definitions(system_chapter3_quick_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_chapter3_quick_system_test cosafe)
  # Chapter 2: the 2-agent co-safe experiment's quick variant.
  cosafe_test(system_chapter2_quick_system_test
    SOURCES chapter2_quick_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS system TIMEOUT 900)
  target_compile_definitions(system_chapter2_quick_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_chapter2_quick_system_test cosafe)
  # The soft limb on the lab PC, emulated: Q_safe trained in process, emulator, gateway, diamond over gRPC.
  if(TARGET cosafe-limb-gateway AND TARGET cosafe-limb-emulator)
    cosafe_test(system_limb_gateway_system_test
      SOURCES limb_gateway_system_test.cc
      DEPS cosafe::experiment cosafe::nn cosafe::store cosafe::core cosafe::grpc_proto gRPC::grpc++
      LABELS system TIMEOUT 600)
    target_compile_definitions(system_limb_gateway_system_test PRIVATE
      COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BINARY="$<TARGET_FILE:cosafe>"
      COSAFE_GATEWAY_BINARY="$<TARGET_FILE:cosafe-limb-gateway>"
      COSAFE_EMULATOR_BINARY="$<TARGET_FILE:cosafe-limb-emulator>")
    add_dependencies(system_limb_gateway_system_test cosafe cosafe-limb-gateway cosafe-limb-emulator)
    if(TARGET cosafe-limb-fil AND COSAFE_LIMB_FIRMWARE_ELF)
      target_compile_definitions(system_limb_gateway_system_test PRIVATE
        COSAFE_FIL_BINARY="$<TARGET_FILE:cosafe-limb-fil>" COSAFE_FIRMWARE_ELF="${COSAFE_LIMB_FIRMWARE_ELF}")
      add_dependencies(system_limb_gateway_system_test cosafe-limb-fil limb_firmware)
    endif()
  endif()
  cosafe_test(system_cosafe_run_system_test
    SOURCES cosafe_run_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS system TIMEOUT 600)
  target_compile_definitions(system_cosafe_run_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_cosafe_run_system_test cosafe)
  if(TARGET cosafe-learner)
    cosafe_test(system_cosafe_submit_system_test
      SOURCES cosafe_submit_system_test.cc
      DEPS cosafe::core
      LABELS system TIMEOUT 600)
    target_compile_definitions(system_cosafe_submit_system_test PRIVATE
      COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BINARY="$<TARGET_FILE:cosafe>"
      COSAFE_LEARNER_BINARY="$<TARGET_FILE:cosafe-learner>")
    add_dependencies(system_cosafe_submit_system_test cosafe cosafe-learner)
  endif()
endif()

# The pipeline as processes over DDS, across vendors (loopback-only netns).
if(TARGET cosafe::transport_fastdds AND TARGET cosafe::transport_cyclonedds
   AND TARGET cosafe-env-sim AND TARGET cosafe-policy-server AND TARGET cosafe-safety-filter)
  cosafe_test(system_dds_pipeline_system_test
    SOURCES dds_pipeline_system_test.cc
    DEPS cosafe::core
    LABELS system NETNS TIMEOUT 300)
  target_compile_definitions(system_dds_pipeline_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_ENV_SIM="$<TARGET_FILE:cosafe-env-sim>"
    COSAFE_POLICY_SERVER="$<TARGET_FILE:cosafe-policy-server>"
    COSAFE_SAFETY_FILTER="$<TARGET_FILE:cosafe-safety-filter>")
  add_dependencies(system_dds_pipeline_system_test cosafe-env-sim cosafe-policy-server
    cosafe-safety-filter)
endif()

# Distributed mode: the local cluster launcher (deploy/local), one process
# per service, both vendors, submitted over gRPC (loopback-only netns).
if(TARGET cosafe AND TARGET cosafe-learner AND TARGET cosafe-metrics-store
   AND TARGET cosafe-health AND TARGET cosafe::transport_fastdds
   AND TARGET cosafe::transport_cyclonedds)
  cosafe_test(system_distributed_cluster_system_test
    SOURCES distributed_cluster_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS system NETNS TIMEOUT 600)
  target_compile_definitions(system_distributed_cluster_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BUILD_DIR="${PROJECT_BINARY_DIR}"
    COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_distributed_cluster_system_test cosafe cosafe-learner
    cosafe-metrics-store cosafe-health cosafe-env-sim cosafe-policy-server cosafe-safety-filter)
endif()

# Faults of the distributed cluster (issue 9): services killed mid-run and
# started again, the learner killed, SIGTERM (loopback-only netns).
if(TARGET cosafe AND TARGET cosafe-learner AND TARGET cosafe-metrics-store
   AND TARGET cosafe-health AND TARGET cosafe::transport_fastdds
   AND TARGET cosafe::transport_cyclonedds)
  cosafe_test(system_cluster_fault_system_test
    SOURCES cluster_fault_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS system NETNS TIMEOUT 1200)
  target_compile_definitions(system_cluster_fault_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BUILD_DIR="${PROJECT_BINARY_DIR}"
    COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_cluster_fault_system_test cosafe cosafe-learner
    cosafe-metrics-store cosafe-health cosafe-env-sim cosafe-policy-server cosafe-safety-filter)
endif()

# Load (issue 9): 8 env-sims x 64 envs feeding one learner for ~60 s.
if(TARGET cosafe AND TARGET cosafe-learner AND TARGET cosafe-metrics-store
   AND TARGET cosafe-health AND TARGET cosafe::transport_fastdds)
  cosafe_test(system_cluster_load_system_test
    SOURCES cluster_load_system_test.cc
    DEPS cosafe::store cosafe::core
    LABELS load NETNS TIMEOUT 900)
  target_compile_definitions(system_cluster_load_system_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" COSAFE_BUILD_DIR="${PROJECT_BINARY_DIR}"
    COSAFE_BINARY="$<TARGET_FILE:cosafe>")
  add_dependencies(system_cluster_load_system_test cosafe cosafe-learner
    cosafe-metrics-store cosafe-health cosafe-env-sim cosafe-policy-server cosafe-safety-filter)
  # A load test measures the machine: alone (12 processes on 2 cores starve
  # whatever runs beside them, and are starved by it). Not in `make test`
  # (label load): `make test-load`.
  set_tests_properties(system_cluster_load_system_test PROPERTIES RUN_SERIAL TRUE)
endif()

# A network partition between two namespaces joined by a veth pair
# (issue 9): Python, like the launcher test; runs under netns-run.
if(TARGET cosafe AND TARGET cosafe-learner AND TARGET cosafe-metrics-store
   AND TARGET cosafe-health AND TARGET cosafe::transport_fastdds)
  add_test(NAME system_partition_fault_system_test
    COMMAND ${COSAFE_NETNS_RUN} /usr/bin/python3
            ${CMAKE_CURRENT_SOURCE_DIR}/partition_fault_system_test.py)
  set_tests_properties(system_partition_fault_system_test PROPERTIES
    LABELS system TIMEOUT 600
    ENVIRONMENT "COSAFE_SOURCE_DIR=${PROJECT_SOURCE_DIR};COSAFE_BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()
