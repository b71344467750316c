find_package(GTest REQUIRED)
include(GoogleTest)

# Real data sets shared beside the repository (not part of it).
set(LANDMARC_DATASETS_DIR "${PROJECT_SOURCE_DIR}/../shared/datasets" CACHE PATH
    "Folder holding the shared RSSI data sets")
add_subdirectory(unit)
add_subdirectory(observability)
add_subdirectory(bench)
