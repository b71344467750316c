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
add_subdirectory(observability)
add_subdirectory(bench)
add_subdirectory(deploy)
add_subdirectory(integration)
add_subdirectory(interop)
