# What both command-line executables share: option checks, the front end.
add_library(landmarc_cli STATIC landmarc/cli_support.cpp landmarc/cli_main.cpp)
target_link_libraries(landmarc_cli PUBLIC landmarc_core CLI11::CLI11 PRIVATE landmarc_warnings)
target_compile_definitions(landmarc_cli PRIVATE LANDMARC_SERVICE_DIR="${LANDMARC_SERVICE_BIN_DIR}")

# landmarc: the offline commands; it does not load Fast DDS.
add_executable(landmarc
  landmarc/main.cpp
  landmarc/cmd_locate.cpp
  landmarc/cmd_evaluate.cpp
  landmarc/cmd_simulate.cpp
  landmarc/cmd_paper.cpp
  landmarc/cmd_live.cpp
)
target_link_libraries(landmarc PRIVATE landmarc_cli landmarc_process landmarc_warnings)
target_compile_definitions(landmarc PRIVATE LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")

# landmarc-live: `landmarc up` and `landmarc swap-locator`, which talk DDS and
# start the service executables; it sits beside them.
add_executable(landmarc-live
  landmarc/live_main.cpp
  landmarc/cmd_up.cpp
  landmarc/cmd_swap_locator.cpp
)
target_link_libraries(landmarc-live PRIVATE landmarc_cli landmarc_process landmarc_dds
                                            landmarc_warnings)
target_compile_definitions(landmarc-live PRIVATE
                           LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
set_target_properties(landmarc-live PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${LANDMARC_SERVICE_BIN_DIR})
# `landmarc up` runs it: building landmarc builds it too.
add_dependencies(landmarc landmarc-live)
