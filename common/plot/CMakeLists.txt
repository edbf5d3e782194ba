# hasel_plot: figures as data (Figure / Panel / Series) rendered to PNG and SVG by gnuplot
# (Debian gnuplot-nox: pngcairo and svg terminals), the shared model-comparison layout, and a
# PNG reader (libpng) for tests that check what was drawn. Ground floor: no project deps.
find_package(PNG REQUIRED)
add_library(hasel_plot STATIC src/figure.cpp src/comparison.cpp src/png_image.cpp)
add_library(hasel::plot ALIAS hasel_plot)
target_include_directories(hasel_plot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_plot PRIVATE PNG::PNG)
set_target_properties(hasel_plot PROPERTIES POSITION_INDEPENDENT_CODE ON)
