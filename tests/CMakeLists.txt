find_package(GTest REQUIRED)
include(GoogleTest)

# Real data sets shared beside the repository (not part of it).
# Beside the repository first; a checkout elsewhere falls back to /work/shared.
set(_datasets "${PROJECT_SOURCE_DIR}/../shared/datasets")
if(NOT EXISTS "${_datasets}" AND EXISTS "/work/shared/datasets")
  set(_datasets "/work/shared/datasets")
endif()
set(LANDMARC_DATASETS_DIR "${_datasets}" CACHE PATH "Folder holding the shared RSSI data sets")
add_subdirectory(unit)
add_subdirectory(integration)
add_subdirectory(hub)
# Sanitizer and fuzzing builds run the unit and integration tests (and the
# fuzz targets) only, so they build nothing else.
if(LANDMARC_SANITIZE STREQUAL "" AND NOT LANDMARC_FUZZ)
  add_subdirectory(observability)
  add_subdirectory(bench)
  add_subdirectory(deploy)
  add_subdirectory(interop)
endif()
if(LANDMARC_FUZZ)
  add_subdirectory(fuzz)
endif()
# What the unit and integration tests need, and nothing more (the sanitizer
# builds build this target only).
add_custom_target(unit_and_integration_tests)
foreach(_dir unit integration hub)
  get_property(_targets DIRECTORY ${_dir} PROPERTY BUILDSYSTEM_TARGETS)
  add_dependencies(unit_and_integration_tests ${_targets})
endforeach()
