cmake_minimum_required(VERSION 3.22)
project(hasel_rig VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# CI (test.sh) builds with -DHASEL_WERROR=ON: a warning in the project's own code fails it.
option(HASEL_WERROR "treat compiler warnings in the project's targets as errors" OFF)
if(HASEL_WERROR)
  add_compile_options(-Werror)
endif()
# Sanitizers for every target (.ci/sanitize, preset asan): e.g. -DHASEL_SANITIZE=address,undefined.
# UBSan findings abort (-fno-sanitize-recover), so a report fails the test that caused it.
set(HASEL_SANITIZE "" CACHE STRING "comma-separated -fsanitize= list for every target (empty: none)")
if(HASEL_SANITIZE)
  add_compile_options(-fsanitize=${HASEL_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${HASEL_SANITIZE})
endif()

# Every dependency is a Debian bookworm package (see test.sh for the list).
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(SUNDIALS 6 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Ceres REQUIRED)
find_package(CycloneDDS REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark QUIET)
find_package(SQLite3 REQUIRED)
find_package(Threads REQUIRED)

enable_testing()
include(GoogleTest)
# The tree stays formatted (tools/format.sh --check against .clang-format), checked as a test so
# CI sees it; skipped (return code 2) without clang-format or outside a git checkout.
add_test(NAME format_check COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/format.sh --check)
set_tests_properties(format_check PROPERTIES SKIP_RETURN_CODE 2 LABELS habits)

# The source folder, so tests can find deploy/ files without copying them. Tools never use it:
# they find their data relative to their own executable (common/deploy data_dir.hpp); in the
# build tree, the installed tree's share/hasel-rig is a link to the source folder (so `hasel
# launch` runs its processes in the source root, as the docker images do).
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/share)
file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/share/hasel-rig SYMBOLIC)
set(HASEL_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR})
# Where the read-only shared data lives beside the checkout (absent in some clones).
get_filename_component(HASEL_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" ABSOLUTE)

# Sub-folders that carry a CMakeLists.txt are picked up here, so a new library or
# service needs no edit of this file.
function(hasel_add_subdirs parent)
  file(GLOB children RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/${parent} ${CMAKE_CURRENT_SOURCE_DIR}/${parent}/*)
  list(SORT children)
  foreach(child ${children})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${parent}/${child}/CMakeLists.txt)
      add_subdirectory(${parent}/${child})
    endif()
  endforeach()
endfunction()

# hasel_add_gtest(<name> [SERIAL] SOURCES ... LIBS ...): one GoogleTest executable whose cases
# each become a ctest test. Tests see HASEL_SOURCE_DIR and HASEL_SHARED_DIR.
function(hasel_add_gtest name)
  cmake_parse_arguments(ARG "SERIAL" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}" HASEL_SHARED_DIR="${HASEL_SHARED_DIR}")
  # SERIAL: multi-process timing tests run alone, so CPU-heavy suites beside them cannot
  # starve their processes past the lockstep peer timeouts.
  set(serial FALSE)
  if(ARG_SERIAL)
    set(serial TRUE)
  endif()
  # The properties are set by a CTest include file of our own, read after the discovered tests'
  # (their names in ${name}_TESTS): passed through gtest_discover_tests(PROPERTIES), a list of
  # labels ("integration;netns") came out as LABELS integration netns RUN_SERIAL TRUE, i.e. one
  # label and no RUN_SERIAL, and those suites ran beside CPU-heavy ones.
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  set(props "${CMAKE_CURRENT_BINARY_DIR}/${name}_properties.cmake")
  file(WRITE "${props}"
    "if(DEFINED ${name}_TESTS)\n"
    "  set_tests_properties(\${${name}_TESTS} PROPERTIES LABELS \"${ARG_LABELS}\" RUN_SERIAL ${serial})\n"
    "endif()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${props}")
endfunction()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/idl/CMakeLists.txt)
  add_subdirectory(idl)
endif()
hasel_add_subdirs(common)
hasel_add_subdirs(services)
hasel_add_subdirs(tools)
hasel_add_subdirs(tests)

# cmake --install build --prefix P: the layout common/deploy/include/hasel/deploy/data_dir.hpp
# resolves at run time (no build-time path in the binaries; the tree can be moved):
#   P/bin/hasel, P/libexec/hasel-rig/<service>, P/share/hasel-rig/deploy/, P/share/doc/hasel-rig/
include(GNUInstallDirs)
install(TARGETS hasel RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
foreach(svc recorder reference_generator sensor_acquisition controller amplifier_output plant_simulator)
  if(TARGET ${svc})
    install(TARGETS ${svc} RUNTIME DESTINATION ${CMAKE_INSTALL_LIBEXECDIR}/hasel-rig)
  endif()
endforeach()
install(DIRECTORY deploy/ DESTINATION ${CMAKE_INSTALL_DATADIR}/hasel-rig/deploy)
# The dashboard's bundled page is looked up beside the executable (tools/dashboard).
if(HASEL_WEB_AVAILABLE)
  install(DIRECTORY ${HASEL_WEB_OUT_DIR}/ DESTINATION ${CMAKE_INSTALL_BINDIR}/web OPTIONAL)
endif()
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/hasel-rig)
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/hasel-rig/docs)
