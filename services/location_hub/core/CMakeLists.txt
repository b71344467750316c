# The location hub's pure core: records, zone validation, fence engine and
# the history stores (SQLite, PostgreSQL). No DDS; the service links it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET GLOBAL sqlite3)
find_package(PostgreSQL REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

add_library(landmarc_hub_core STATIC
  src/validate.cpp
  src/fences.cpp
  src/store_common.cpp
  src/sqlite_store.cpp
  src/postgres_store.cpp
)
target_include_directories(landmarc_hub_core PUBLIC include PRIVATE src)
target_link_libraries(landmarc_hub_core
  PRIVATE PkgConfig::SQLITE3 PostgreSQL::PostgreSQL nlohmann_json::nlohmann_json landmarc_warnings)
