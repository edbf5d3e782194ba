// Checks of a rendered figure: both files exist and are not trivially small, the PNG has the
// size the figure asked for, and each named colour covers at least `min_pixels` pixels (a
// curve of that colour was drawn; the legend sample alone is ~30 pixels).
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "hasel/plot/figure.hpp"
#include "hasel/plot/png_image.hpp"

namespace hasel::plot::testing {

inline std::string slurp(const std::string& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void expect_figure(const std::string& base, std::size_t width,
                          const std::vector<std::string>& colors, std::size_t min_pixels = 300) {
  namespace fs = std::filesystem;
  ASSERT_TRUE(fs::exists(base + ".png")) << base;
  ASSERT_TRUE(fs::exists(base + ".svg")) << base;
  EXPECT_GT(fs::file_size(base + ".png"), 10000u) << base;
  EXPECT_GT(fs::file_size(base + ".svg"), 10000u) << base;
  const RgbImage img = read_png(base + ".png");
  EXPECT_EQ(img.width, width) << base;
  EXPECT_GT(img.height, 300u) << base;
  for (const auto& c : colors)
    EXPECT_GE(img.count_near(c, 40), min_pixels)
        << base << ": colour " << c << " (a curve) not drawn";
  const std::string svg = slurp(base + ".svg");
  EXPECT_NE(svg.find("<svg"), std::string::npos);
  EXPECT_NE(svg.find("gnuplot"), std::string::npos) << "the SVG is gnuplot's";
  for (const auto& c : colors) {  // gnuplot's svg writes colours as rgb(  0, 114, 178)
    const long v = std::strtol(c.c_str() + 1, nullptr, 16);
    char rgb[40];
    std::snprintf(rgb, sizeof rgb, "rgb(%3ld, %3ld, %3ld)", (v >> 16) & 255, (v >> 8) & 255,
                  v & 255);
    EXPECT_NE(svg.find(rgb), std::string::npos)
        << base << ".svg: colour " << c << " (" << rgb << ")";
  }
}

class TempDir {
 public:
  explicit TempDir(const std::string& name) {
    path = (std::filesystem::temp_directory_path() /
            ("hasel_plot_" + name + "-" + std::to_string(::getpid())))
               .string();
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    if (!::testing::Test::HasFailure()) std::filesystem::remove_all(path, ec);
  }
  std::string path;
};

}  // namespace hasel::plot::testing
