#include "landmarc/cdf_plot.hpp"

#include "landmarc/output_file.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>

namespace landmarc {
namespace {

std::string escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '&':
        out += "&amp;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// A "nice" axis step (1, 2 or 5 times a power of ten) giving about n ticks.
double nice_step(double range, int n) {
  const double raw = range / n;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  for (double f : {1.0, 2.0, 5.0, 10.0})
    if (raw <= f * mag) return f * mag;
  return 10 * mag;
}

constexpr const char* kColors[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd",
                                   "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"};
constexpr const char* kDashes[] = {"", "6,3", "2,2", "8,3,2,3"};

}  // namespace

std::string render_cdf_svg(const std::string& title, const std::vector<CdfSeries>& series) {
  const double W = 720, H = 480, left = 70, right = 170, top = 40, bottom = 60;
  const double pw = W - left - right, ph = H - top - bottom;
  double xmax = 0;
  for (const auto& s : series)
    for (double e : s.errors_m) xmax = std::max(xmax, e);
  const double step = nice_step(xmax > 0 ? xmax : 1.0, 6);
  xmax = std::max(step, std::ceil(xmax / step) * step);
  auto X = [&](double v) { return left + pw * v / xmax; };
  auto Y = [&](double pct) { return top + ph * (1 - pct / 100.0); };

  std::string svg = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {} {}\" "
      "font-family=\"sans-serif\" font-size=\"13\">\n"
      "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<text x=\"{}\" y=\"24\" text-anchor=\"middle\" font-size=\"16\">{}</text>\n",
      W, H, W, H, left + pw / 2, escape(title));
  // Grid and axes.
  for (double v = 0; v <= xmax + 1e-9; v += step)
    svg += fmt::format(
        "<line x1=\"{0:.1f}\" y1=\"{1:.1f}\" x2=\"{0:.1f}\" y2=\"{2:.1f}\" stroke=\"#ddd\"/>"
        "<text x=\"{0:.1f}\" y=\"{3:.1f}\" text-anchor=\"middle\">{4:g}</text>\n",
        X(v), top, top + ph, top + ph + 18, v);
  for (int pct = 0; pct <= 100; pct += 20)
    svg += fmt::format(
        "<line x1=\"{0:.1f}\" y1=\"{1:.1f}\" x2=\"{2:.1f}\" y2=\"{1:.1f}\" stroke=\"#ddd\"/>"
        "<text x=\"{3:.1f}\" y=\"{4:.1f}\" text-anchor=\"end\">{5}%</text>\n",
        left, Y(pct), left + pw, left - 6, Y(pct) + 4, pct);
  svg += fmt::format(
      "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>\n"
      "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">Error distance (m)</text>\n"
      "<text transform=\"translate(18,{}) rotate(-90)\" text-anchor=\"middle\">"
      "Cumulative percentile of error distance</text>\n",
      left, top, pw, ph, left + pw / 2, H - 15, top + ph / 2);
  // One step line per series: the empirical CDF.
  for (std::size_t i = 0; i < series.size(); ++i) {
    std::vector<double> e = series[i].errors_m;
    std::sort(e.begin(), e.end());
    const char* color = kColors[i % std::size(kColors)];
    const char* dash = kDashes[(i / std::size(kColors) + i) % std::size(kDashes)];
    std::string points = fmt::format("{:.2f},{:.2f}", X(0), Y(0));
    for (std::size_t j = 0; j < e.size(); ++j) {
      const double before = 100.0 * static_cast<double>(j) / static_cast<double>(e.size());
      const double after = 100.0 * static_cast<double>(j + 1) / static_cast<double>(e.size());
      points += fmt::format(" {0:.2f},{1:.2f} {0:.2f},{2:.2f}", X(e[j]), Y(before), Y(after));
    }
    if (!e.empty()) points += fmt::format(" {:.2f},{:.2f}", X(xmax), Y(100));
    svg += fmt::format(
        "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"2\" stroke-dasharray=\"{}\" "
        "points=\"{}\"/>\n",
        color, dash, points);
    const double ly = top + 16 + 20.0 * static_cast<double>(i);
    svg += fmt::format(
        "<line x1=\"{0:.1f}\" y1=\"{1:.1f}\" x2=\"{2:.1f}\" y2=\"{1:.1f}\" stroke=\"{3}\" "
        "stroke-width=\"2\" stroke-dasharray=\"{4}\"/>"
        "<text x=\"{5:.1f}\" y=\"{6:.1f}\">{7} (n={8})</text>\n",
        left + pw + 12, ly, left + pw + 40, color, dash, left + pw + 46, ly + 4,
        escape(series[i].label), e.size());
  }
  svg += "</svg>\n";
  return svg;
}

void write_cdf_svg(const std::filesystem::path& path, const std::string& title,
                   const std::vector<CdfSeries>& series) {
  OutputFile out(path);
  out.write(render_cdf_svg(title, series));
  out.finish();
}

}  // namespace landmarc
