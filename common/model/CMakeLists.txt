add_library(hasel_model src/model_file.cpp src/effects.cpp)
target_include_directories(hasel_model PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_model PUBLIC nlohmann_json::nlohmann_json)
