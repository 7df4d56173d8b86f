# The design server's engine side (issue 19, docs/server.md when done): the persistent job queue of one
# node (SQLite). Above design, below host/.
find_package(SQLite3 REQUIRED)
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_server STATIC ${sources})
target_link_libraries(castforge_server PUBLIC castforge_core PRIVATE SQLite::SQLite3)
