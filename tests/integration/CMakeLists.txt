# Integration tests: real service processes on their own DDS domain.
add_executable(location_recorder location_recorder.cpp)
target_link_libraries(location_recorder PRIVATE landmarc_dds landmarc_warnings)
