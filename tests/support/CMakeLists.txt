# Helpers shared by test suites (header only): tests/support/hasel_cli.hpp runs the hasel
# command line as a child process. Link `hasel_test_support`, define HASEL_CLI_EXE.
add_library(hasel_test_support INTERFACE)
target_include_directories(hasel_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_test_support INTERFACE hasel_deploy GTest::gtest)
