#pragma once
// The dashboard's static files, built into the binary by embed_assets.cmake.
#include <cstddef>
#include <string_view>

namespace landmarc::obs::web {

struct Asset {
  std::string_view path;  // URL path, e.g. "/app.js"
  std::string_view content_type;
  const unsigned char* data;
  std::size_t size;
};

extern const Asset kAssets[];
extern const std::size_t kAssetCount;

}  // namespace landmarc::obs::web
