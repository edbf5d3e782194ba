#include "hasel/plot/png_image.hpp"

#include <png.h>

#include <algorithm>
#include <cstdlib>

#include "hasel/plot/figure.hpp"

namespace hasel::plot {

RgbImage read_png(const std::string& path) {
  png_image img{};
  img.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&img, path.c_str()))
    throw PlotError(path + ": not a readable PNG (" + img.message + ")");
  img.format = PNG_FORMAT_RGB;
  RgbImage out;
  out.width = img.width;
  out.height = img.height;
  out.rgb.resize(PNG_IMAGE_SIZE(img));
  png_color white{255, 255, 255};
  if (!png_image_finish_read(&img, &white, out.rgb.data(), 0, nullptr)) {
    const std::string msg = img.message;
    png_image_free(&img);
    throw PlotError(path + ": cannot decode PNG (" + msg + ")");
  }
  return out;
}

std::size_t RgbImage::count_near(const std::string& color, int tolerance, std::size_t x0,
                                 std::size_t y0, std::size_t x1, std::size_t y1) const {
  if (color.size() != 7 || color[0] != '#')
    throw PlotError("colour '" + color + "' is not #RRGGBB");
  const long v = std::strtol(color.c_str() + 1, nullptr, 16);
  const int r = (v >> 16) & 255, g = (v >> 8) & 255, b = v & 255;
  x1 = std::min(x1, width);
  y1 = std::min(y1, height);
  std::size_t n = 0;
  for (std::size_t y = y0; y < y1; ++y)
    for (std::size_t x = x0; x < x1; ++x) {
      const std::uint8_t* p = &rgb[3 * (y * width + x)];
      if (std::abs(p[0] - r) <= tolerance && std::abs(p[1] - g) <= tolerance &&
          std::abs(p[2] - b) <= tolerance)
        ++n;
    }
  return n;
}

}  // namespace hasel::plot
