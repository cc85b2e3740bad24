# Tests of deploy/: the cosafe-health probe against a real gRPC server, the
# docker-compose file (validated with Debian's docker-compose, no engine),
# and the local cluster launcher (deploy/local/cosafe-local-cluster) under
# netns-run with the service binaries of this build.
if(TARGET cosafe-health)
  cosafe_test(deploy_health_probe_test
    SOURCES health_probe_test.cc
    DEPS gRPC::grpc++
    LABELS unit TIMEOUT 120)
  target_compile_definitions(deploy_health_probe_test PRIVATE
    COSAFE_HEALTH_BINARY="$<TARGET_FILE:cosafe-health>" COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(deploy_health_probe_test cosafe-health)
endif()

find_package(yaml-cpp QUIET)
if(TARGET yaml-cpp)
  cosafe_test(deploy_compose_config_test
    SOURCES compose_config_test.cc
    DEPS yaml-cpp
    LABELS unit TIMEOUT 120)
  target_compile_definitions(deploy_compose_config_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

# The launcher test is Python (the launcher is); it finds the binaries in
# this build tree and runs inside a loopback-only network namespace.
if(TARGET cosafe-health AND TARGET cosafe-metrics-store)
  add_test(NAME deploy_local_cluster_system_test
    COMMAND ${COSAFE_NETNS_RUN} /usr/bin/python3
            ${CMAKE_CURRENT_SOURCE_DIR}/local_cluster_system_test.py)
  set_tests_properties(deploy_local_cluster_system_test PROPERTIES
    LABELS system TIMEOUT 600
    ENVIRONMENT "COSAFE_SOURCE_DIR=${PROJECT_SOURCE_DIR};COSAFE_BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()

# deploy/limb (the lab PC of the soft limb): the udev rule, the systemd unit
# and the gateway's config file, read by the gateway binary of this build.
if(TARGET cosafe-limb-gateway)
  cosafe_test(deploy_limb_deploy_test
    SOURCES limb_deploy_test.cc
    LABELS unit TIMEOUT 60)
  target_compile_definitions(deploy_limb_deploy_test PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_LIMB_GATEWAY_BINARY="$<TARGET_FILE:cosafe-limb-gateway>")
  add_dependencies(deploy_limb_deploy_test cosafe-limb-gateway)
endif()
