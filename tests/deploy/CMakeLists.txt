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

# A subscriber and forger of LANDMARC topics for the multihost and security tests.
add_executable(landmarc-dds-probe dds_probe.cpp)
target_link_libraries(landmarc-dds-probe PRIVATE landmarc_dds_types CLI11::CLI11 landmarc_warnings)

# Root only (network namespaces); exit 77 = skipped elsewhere.
add_test(NAME deploy.security_probes
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_security_probes.sh ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:landmarc-dds-probe>)
set_tests_properties(deploy.security_probes PROPERTIES LABELS security TIMEOUT 180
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
set_tests_properties(deploy.security_services PROPERTIES LABELS security TIMEOUT 300
                     SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)
