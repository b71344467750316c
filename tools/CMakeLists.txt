add_executable(landmarc
  landmarc/main.cpp
  landmarc/cli_support.cpp
  landmarc/cmd_locate.cpp
  landmarc/cmd_evaluate.cpp
)
target_link_libraries(landmarc PRIVATE landmarc_core CLI11::CLI11 landmarc_warnings)
