#pragma once
// The console reporter every castforge benchmark uses: Google Benchmark's own table, then a summary
// printed from the median real time of each benchmark (the only run when there are no repetitions),
// keyed "function" or "function/args", in the benchmark's time unit.
#include <benchmark/benchmark.h>

#include <functional>
#include <map>
#include <set>
#include <string>

namespace castforge::bench {

class MedianReporter : public benchmark::ConsoleReporter {
 public:
  using Summary = std::function<void(const std::map<std::string, double>& median_times)>;
  explicit MedianReporter(Summary summary) : summary_(std::move(summary)) {}

  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const auto& run : runs) {
      if (run.error_occurred) continue;
      const bool aggregate = run.run_type == Run::RT_Aggregate;
      if (aggregate && run.aggregate_name != "median") continue;
      std::string name = run.run_name.function_name;
      if (!run.run_name.args.empty()) name += "/" + run.run_name.args;
      if (!aggregate && medians_.count(name)) continue;
      if (aggregate) medians_.insert(name);
      times_[name] = run.GetAdjustedRealTime();
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    summary_(times_);
  }

 private:
  Summary summary_;
  std::map<std::string, double> times_;
  std::set<std::string> medians_;
};

/// Initializes Google Benchmark, runs everything registered with `reporter`, shuts down.
inline int runBenchmarks(int argc, char** argv, MedianReporter::Summary summary) {
  benchmark::Initialize(&argc, argv);
  MedianReporter reporter(std::move(summary));
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}

}  // namespace castforge::bench
