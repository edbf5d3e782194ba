# hasel_dashboard: the live dashboard's server (dashboard.hpp), the operator e-stop it and
# `hasel estop` share (operator_estop.hpp), the Foxglove WebSocket bridge
# (foxglove_bridge.hpp), and the bundle of the dashboard page.
#
# The page (web/dashboard/) is built from npm packages (uPlot, bundled by esbuild) into
# <build>/tools/hasel/web, beside the hasel executable, where the server looks for it. The
# npm packages are installed from web/package-lock.json into <build>/web-node (never into the
# source tree); the Node.js tests (tests/observe) take their packages from there too.
# Debian's cpp-httplib is compiled (libcpp-httplib.so): its pkg-config flags (the SSL/zlib/
# brotli defines) must match the library's.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HASEL_HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

find_path(WEBSOCKETPP_INCLUDE_DIR websocketpp/server.hpp REQUIRED)
find_path(ASIO_INCLUDE_DIR asio.hpp REQUIRED)

add_library(hasel_dashboard STATIC dashboard.cpp foxglove_bridge.cpp operator_estop.cpp)
target_include_directories(hasel_dashboard PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
  ${WEBSOCKETPP_INCLUDE_DIR} ${ASIO_INCLUDE_DIR})
# websocketpp on Debian's standalone asio (libasio-dev), not Boost.Asio.
target_compile_definitions(hasel_dashboard PRIVATE ASIO_STANDALONE)
target_link_libraries(hasel_dashboard PUBLIC hasel_observe Threads::Threads PRIVATE PkgConfig::HASEL_HTTPLIB)

find_program(HASEL_NODE node)
find_program(HASEL_NPM npm)
set(HASEL_WEB_NODE_DIR ${CMAKE_BINARY_DIR}/web-node CACHE INTERNAL "node_modules of web/package.json")
set(HASEL_WEB_OUT_DIR ${CMAKE_BINARY_DIR}/tools/hasel/web CACHE INTERNAL "bundled dashboard page")
if(HASEL_NODE AND HASEL_NPM)
  set(HASEL_WEB_AVAILABLE ON CACHE INTERNAL "node + npm found: the page is bundled")
  set(web_src ${HASEL_SOURCE_DIR}/web)
  set(stamp ${HASEL_WEB_NODE_DIR}/npm-ci.stamp)
  add_custom_command(OUTPUT ${stamp}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${HASEL_WEB_NODE_DIR}
    COMMAND ${CMAKE_COMMAND} -E copy ${web_src}/package.json ${web_src}/package-lock.json ${HASEL_WEB_NODE_DIR}
    COMMAND ${HASEL_NPM} ci --prefix ${HASEL_WEB_NODE_DIR} --no-audit --no-fund --loglevel=error
    COMMAND ${CMAKE_COMMAND} -E touch ${stamp}
    DEPENDS ${web_src}/package.json ${web_src}/package-lock.json
    COMMENT "npm ci (web/package-lock.json) into ${HASEL_WEB_NODE_DIR}")
  file(GLOB web_files CONFIGURE_DEPENDS ${web_src}/dashboard/*)
  add_custom_command(OUTPUT ${HASEL_WEB_OUT_DIR}/index.html ${HASEL_WEB_OUT_DIR}/dashboard.js
    COMMAND ${HASEL_NODE} ${web_src}/build.mjs --node-modules ${HASEL_WEB_NODE_DIR}/node_modules
            --out ${HASEL_WEB_OUT_DIR}
    DEPENDS ${stamp} ${web_src}/build.mjs ${web_files}
    COMMENT "bundling the dashboard page into ${HASEL_WEB_OUT_DIR}")
  add_custom_target(hasel_web ALL DEPENDS ${HASEL_WEB_OUT_DIR}/index.html)
  add_dependencies(hasel_dashboard hasel_web)
else()
  set(HASEL_WEB_AVAILABLE OFF CACHE INTERNAL "node + npm found: the page is bundled")
  message(WARNING "node/npm not found: the dashboard page is not bundled and its browser test "
                  "is not registered (the server still serves /api/*)")
endif()

# The dashboard's CPU overhead on a lockstep rig (docs/observe.md).
add_executable(bench_dashboard bench_dashboard.cpp)
target_link_libraries(bench_dashboard PRIVATE hasel_deploy PkgConfig::HASEL_HTTPLIB Threads::Threads)
