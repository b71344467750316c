# Deployment: container image and compose files (unit), the services across
# network namespaces (multihost) and DDS Security (security).
find_package(Python3 REQUIRED COMPONENTS Interpreter)

add_test(NAME deploy.compose_config
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_compose.py
                 ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy.compose_config PROPERTIES LABELS unit TIMEOUT 120)

add_test(NAME deploy.image_entrypoint
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_entrypoint.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy.image_entrypoint PROPERTIES LABELS unit TIMEOUT 60)

# The sorting of sanitizer reports that fails a sanitizer run (deploy/test.sh --sanitize).
add_test(NAME deploy.check_sanitizer_reports
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_check_sanitizer_reports.py
                 ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy.check_sanitizer_reports PROPERTIES LABELS unit TIMEOUT 120)

# A subscriber and forger of LANDMARC topics for the multihost and security tests.
add_executable(landmarc-dds-probe dds_probe.cpp)
target_link_libraries(landmarc-dds-probe PRIVATE landmarc_dds_types CLI11::CLI11 landmarc_warnings)

# Root only (network namespaces); exit 77 = skipped elsewhere.
add_test(NAME deploy.security_probes
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_security_probes.sh ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:landmarc-dds-probe>)
set_tests_properties(deploy.security_probes PROPERTIES LABELS security TIMEOUT 240
                     SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)

# The real services across network namespaces (see tests/deploy/test_multihost.sh).
foreach(mode multicast discovery)
  add_test(NAME deploy.multihost_${mode}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_multihost.sh ${PROJECT_SOURCE_DIR}
                   ${LANDMARC_SERVICE_BIN_DIR} $<TARGET_FILE:landmarc-dds-probe> ${mode})
  set_tests_properties(deploy.multihost_${mode} PROPERTIES LABELS multihost TIMEOUT 300
                       SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)
endforeach()
add_test(NAME deploy.security_services
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_security_services.sh ${PROJECT_SOURCE_DIR}
                 ${LANDMARC_SERVICE_BIN_DIR} $<TARGET_FILE:landmarc-dds-probe>)
set_tests_properties(deploy.security_services PROPERTIES LABELS security TIMEOUT 420
                     SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)

# Real containers on a real Docker engine (label container; root only, exit
# 77 = skipped elsewhere). The image is built once per run (the fixture) and
# shared by the compose tests; they take the engine in turn (RESOURCE_LOCK).
# The fixture puts this build's binaries on the Dockerfile's runtime stage;
# deploy.container_image_source (label image-source, run on request:
# ./deploy/test.sh -L image-source) builds the Dockerfile whole, compiler
# stage included, under another tag.
add_test(NAME deploy.container_image
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_containers.py image
                 ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(deploy.container_image PROPERTIES LABELS container TIMEOUT 3600
                     SKIP_RETURN_CODE 77 FIXTURES_SETUP landmarc_image
                     RESOURCE_LOCK docker_engine)
add_test(NAME deploy.container_image_source
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_containers.py image
                 ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy.container_image_source PROPERTIES LABELS image-source TIMEOUT 3600
                     SKIP_RETURN_CODE 77 RESOURCE_LOCK docker_engine
                     ENVIRONMENT LANDMARC_IMAGE=landmarc:from-source)
set(_containers ${CMAKE_CURRENT_SOURCE_DIR}/test_containers.py)
add_test(NAME deploy.container_compose
         COMMAND ${Python3_EXECUTABLE} ${_containers} compose ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:cyclone_subscriber>)
add_test(NAME deploy.container_discovery
         COMMAND ${Python3_EXECUTABLE} ${_containers} variant ${PROJECT_SOURCE_DIR} discovery)
add_test(NAME deploy.container_secure
         COMMAND ${Python3_EXECUTABLE} ${_containers} variant ${PROJECT_SOURCE_DIR} secure)
add_test(NAME deploy.container_scale
         COMMAND ${Python3_EXECUTABLE} ${_containers} scale ${PROJECT_SOURCE_DIR})
add_test(NAME deploy.container_faults
         COMMAND ${Python3_EXECUTABLE} ${_containers} faults ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy.container_compose deploy.container_discovery deploy.container_secure
                     deploy.container_scale deploy.container_faults
                     PROPERTIES LABELS container TIMEOUT 600 SKIP_RETURN_CODE 77
                     FIXTURES_REQUIRED landmarc_image RESOURCE_LOCK docker_engine)
