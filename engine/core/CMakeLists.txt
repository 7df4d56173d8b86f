add_library(castforge_core STATIC error.cpp atomic_file.cpp output_folder.cpp)
target_include_directories(castforge_core PUBLIC ${PROJECT_SOURCE_DIR}/engine)
