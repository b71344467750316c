add_executable(landmarc
  landmarc/main.cpp
  landmarc/cli_support.cpp
  landmarc/cmd_locate.cpp
  landmarc/cmd_evaluate.cpp
  landmarc/cmd_simulate.cpp
  landmarc/cmd_paper.cpp
  landmarc/cmd_up.cpp
  landmarc/cmd_swap_locator.cpp
)
target_link_libraries(landmarc PRIVATE landmarc_core landmarc_process CLI11::CLI11 landmarc_warnings)
target_compile_definitions(landmarc PRIVATE LANDMARC_SITES_DIR="${PROJECT_SOURCE_DIR}/deploy/sites")
# `landmarc up` talks DDS and starts the service executables.
target_link_libraries(landmarc PRIVATE landmarc_dds)
target_compile_definitions(landmarc PRIVATE LANDMARC_SERVICE_DIR="${LANDMARC_SERVICE_BIN_DIR}")
