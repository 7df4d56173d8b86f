#include "server/prometheus.h"

#include <nlohmann/json.hpp>

#include <cstdio>

namespace castforge::server {

const std::vector<double>& stageDurationBuckets() {
  static const std::vector<double> buckets = {0.1, 0.25, 0.5, 1, 2.5, 5, 10, 25, 50, 100, 250, 500, 1000, 2500};
  return buckets;
}

namespace {

std::string num(double v) {
  char text[64];
  std::snprintf(text, sizeof text, "%.10g", v);
  return text;
}

void header(std::string& out, const char* name, const char* type, const char* help) {
  out += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " " + type + "\n";
}

}  // namespace

std::string prometheusText(const ServerMetrics& m) {
  std::string out;
  header(out, "castforge_jobs", "gauge", "Jobs by state.");
  for (const auto& [state, n] : m.jobs) out += std::string("castforge_jobs{state=\"") + jobStateName(state) + "\"} " + std::to_string(n) + "\n";
  header(out, "castforge_queue_depth", "gauge", "Jobs waiting for a worker.");
  out += "castforge_queue_depth " + std::to_string(m.jobs.count(JobState::Queued) ? m.jobs.at(JobState::Queued) : 0) + "\n";
  header(out, "castforge_workers_alive", "gauge", "Workers that sent a heartbeat recently.");
  out += "castforge_workers_alive " + std::to_string(m.workers_alive) + "\n";
  header(out, "castforge_node_jobs_running", "gauge", "Jobs this process's workers are running.");
  out += "castforge_node_jobs_running " + std::to_string(m.jobs_running_here) + "\n";
  header(out, "castforge_node_memory_reserved_bytes", "gauge", "Estimated peak memory of this process's running jobs.");
  out += "castforge_node_memory_reserved_bytes " + num(m.memory_reserved_bytes) + "\n";
  header(out, "castforge_node_memory_budget_bytes", "gauge", "Memory this process's jobs may reserve together.");
  out += "castforge_node_memory_budget_bytes " + num(m.memory_budget_bytes) + "\n";

  // Histograms per stage, from the done jobs' timings (cumulative buckets).
  const auto& bounds = stageDurationBuckets();
  struct Histogram {
    std::vector<std::size_t> counts;
    std::size_t count = 0;
    double sum = 0;
  };
  std::map<std::string, Histogram> stages;
  for (const std::string& text : m.timings_json) {
    nlohmann::json t = nlohmann::json::parse(text, nullptr, false);
    if (!t.is_object()) continue;
    for (const auto& [stage, value] : t.items()) {
      if (!value.is_number()) continue;
      Histogram& h = stages[stage];
      if (h.counts.empty()) h.counts.assign(bounds.size(), 0);
      const double s = value.get<double>();
      for (std::size_t i = 0; i < bounds.size(); ++i) h.counts[i] += s <= bounds[i];
      ++h.count;
      h.sum += s;
    }
  }
  header(out, "castforge_stage_duration_seconds", "histogram", "Wall-clock seconds of each pipeline stage of done jobs (metrics.json timings_s).");
  for (const auto& [stage, h] : stages) {
    const std::string label = "stage=\"" + stage + "\"";
    for (std::size_t i = 0; i < bounds.size(); ++i)
      out += "castforge_stage_duration_seconds_bucket{" + label + ",le=\"" + num(bounds[i]) + "\"} " + std::to_string(h.counts[i]) + "\n";
    out += "castforge_stage_duration_seconds_bucket{" + label + ",le=\"+Inf\"} " + std::to_string(h.count) + "\n";
    out += "castforge_stage_duration_seconds_sum{" + label + "} " + num(h.sum) + "\n";
    out += "castforge_stage_duration_seconds_count{" + label + "} " + std::to_string(h.count) + "\n";
  }
  header(out, "castforge_http_responses_total", "counter", "HTTP responses of this process by status code.");
  for (const auto& [code, n] : m.http_responses) out += "castforge_http_responses_total{code=\"" + std::to_string(code) + "\"} " + std::to_string(n) + "\n";
  return out;
}

}  // namespace castforge::server
