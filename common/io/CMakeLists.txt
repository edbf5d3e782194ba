add_library(hasel_io src/experiment_csv.cpp)
target_include_directories(hasel_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_io PUBLIC nlohmann_json::nlohmann_json)
