// Reads a PNG into 8-bit RGB (libpng's simplified API), for checks of what a figure shows.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace hasel::plot {

struct RgbImage {
  std::size_t width = 0, height = 0;
  std::vector<std::uint8_t> rgb;  // row-major, 3 bytes per pixel

  // Pixels within `tolerance` (max per-channel difference) of colour "#RRGGBB", in the
  // rectangle [x0, x1) x [y0, y1) (clipped; default the whole image).
  std::size_t count_near(const std::string& color, int tolerance, std::size_t x0 = 0,
                         std::size_t y0 = 0, std::size_t x1 = SIZE_MAX,
                         std::size_t y1 = SIZE_MAX) const;
};

// Throws PlotError naming the file if it is missing or not a PNG.
RgbImage read_png(const std::string& path);

}  // namespace hasel::plot
