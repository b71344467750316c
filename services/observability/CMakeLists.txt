# Metrics, health and the accuracy monitor's dashboard, shared by the services.
find_package(prometheus-cpp REQUIRED COMPONENTS core)
find_package(nlohmann_json 3 REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian builds cpp-httplib as a library whose ABI depends on its feature
# macros, so its compile flags come from pkg-config.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

# The dashboard's static files are compiled in: the monitor needs no files
# beside it and works offline.
set(WEB_ASSETS index.html app.js style.css hub.js)
set(WEB_ASSETS_CPP ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp)
list(TRANSFORM WEB_ASSETS PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/web/ OUTPUT_VARIABLE WEB_ASSET_PATHS)
string(JOIN "|" WEB_ASSET_NAMES ${WEB_ASSETS})
add_custom_command(
  OUTPUT ${WEB_ASSETS_CPP}
  COMMAND ${CMAKE_COMMAND} -DASSET_DIR=${CMAKE_CURRENT_SOURCE_DIR}/web
          -DASSET_NAMES=${WEB_ASSET_NAMES} -DOUTPUT=${WEB_ASSETS_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  DEPENDS ${WEB_ASSET_PATHS} ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  COMMENT "Embedding dashboard files"
  VERBATIM)

add_library(landmarc_observability STATIC
  src/metrics.cpp
  src/http_server.cpp
  src/dashboard_state.cpp
  src/dashboard_routes.cpp
  src/service_http.cpp
  src/accuracy_observer.cpp
  src/service_observer.cpp
  src/output_watch.cpp
  ${WEB_ASSETS_CPP}
)
target_include_directories(landmarc_observability
  PUBLIC include
  PRIVATE src)
target_link_libraries(landmarc_observability
  PUBLIC landmarc_core prometheus-cpp::core nlohmann_json::nlohmann_json spdlog::spdlog
         CLI11::CLI11 Threads::Threads
  PRIVATE PkgConfig::HTTPLIB landmarc_warnings)
set_target_properties(landmarc_observability PROPERTIES POSITION_INDEPENDENT_CODE ON)

# Replays a readings file through the core locator into the dashboard: the
# real HTTP server and pages without the DDS services.
add_executable(landmarc-dashboard-demo demo/main.cpp)
target_link_libraries(landmarc-dashboard-demo
  PRIVATE landmarc_observability CLI11::CLI11 landmarc_warnings)
