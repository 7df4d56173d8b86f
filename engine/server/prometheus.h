#pragma once
// @brief GET /metrics of the design server, in Prometheus' text exposition format (version 0.0.4).

#include <map>
#include <string>
#include <vector>

#include "server/job_store.h"

namespace castforge::server {

/// What one scrape shows; `timings_json` are done jobs' timings_s objects ({"pattern": 0.45, ...}).
struct ServerMetrics {
  std::map<JobState, std::size_t> jobs;        ///< castforge_jobs{state}; queued is castforge_queue_depth
  std::size_t workers_alive = 0;               ///< castforge_workers_alive
  std::size_t jobs_running_here = 0;           ///< castforge_node_jobs_running (this process's workers)
  double memory_reserved_bytes = 0, memory_budget_bytes = 0;  ///< castforge_node_memory_*_bytes
  std::vector<std::string> timings_json;       ///< castforge_stage_duration_seconds histograms
  std::map<int, std::size_t> http_responses;   ///< castforge_http_responses_total{code}
};

/// The upper bounds of the stage-duration buckets, s.
const std::vector<double>& stageDurationBuckets();
std::string prometheusText(const ServerMetrics& metrics);

}  // namespace castforge::server
