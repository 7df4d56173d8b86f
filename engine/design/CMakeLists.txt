# The design pipeline (paper 1 end to end): the typed DesignJob and its job file, runDesign (stage
# order, overlaps, the rules that join stages), metrics.json and the design folder's format; the
# pattern stage on its own (PatternJob, `castforge pattern`); the second paper's outer layer as a job
# (OuterLayerJob, `castforge outer-layer`) and its inner layer (InnerLayerJob, `castforge inner-layer`). Above
# solid / pattern / thermal / fea / mesh / sample, below host/ and viewer/.
add_library(castforge_design STATIC design_job.cpp design.cpp design_metrics.cpp design_folder.cpp pattern_job.cpp
  outer_layer_job.cpp inner_layer_job.cpp two_layer_job.cpp)
target_link_libraries(castforge_design
  PUBLIC castforge_outer castforge_inner castforge_solid castforge_pattern castforge_fea castforge_mesh castforge_sample nlohmann_json::nlohmann_json
  PRIVATE castforge_thermal TBB::tbb)
