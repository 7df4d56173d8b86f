# The design server (issue 19, docs/server.md): the job queues (SQLite on one node, Redis Streams on
# many), the workers that run engine/design's pipeline, the HTTP API (Boost.Beast: http_front.cpp) and its
# client (cpp-httplib).
# Above design, below host/.
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Boost 1.74 REQUIRED)  # Beast and Asio, header-only; only http_front.cpp includes them
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)  # GLOBAL: the server tests speak HTTP too
pkg_check_modules(HIREDIS REQUIRED IMPORTED_TARGET hiredis)
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_server STATIC ${sources})
target_link_libraries(castforge_server PUBLIC castforge_core castforge_design nlohmann_json::nlohmann_json
                      PRIVATE SQLite::SQLite3 OpenSSL::Crypto PkgConfig::HTTPLIB PkgConfig::HIREDIS Boost::boost Threads::Threads)
