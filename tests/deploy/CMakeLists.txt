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
