#pragma once
// Cumulative distribution of location error as an SVG line chart: error
// distance (m) on x, cumulative percentile on y, one line per series, in the
// style of the LANDMARC paper's figures 5-14.

#include <filesystem>
#include <string>
#include <vector>

namespace landmarc {

struct CdfSeries {
  std::string label;
  std::vector<double> errors_m;
};

std::string render_cdf_svg(const std::string& title, const std::vector<CdfSeries>& series);
void write_cdf_svg(const std::filesystem::path& path, const std::string& title,
                   const std::vector<CdfSeries>& series);

}  // namespace landmarc
