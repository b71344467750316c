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
