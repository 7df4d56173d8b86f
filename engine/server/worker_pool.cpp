#include "server/worker_pool.h"

#include <sys/statvfs.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <fstream>

#include "core/error.h"
#include "core/machine.h"
#include "core/output_folder.h"
#include "core/text.h"
#include "design/design.h"
#include "design/design_folder.h"
#include "server/job_files.h"

namespace castforge::server {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

double secondsSince(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string gigabytes(double bytes) { return formatNumber(std::round(bytes / 1e8) / 10) + " GB"; }

std::string readTimings(const fs::path& metrics) {
  std::ifstream in(metrics);
  try {
    const auto m = nlohmann::json::parse(in);
    if (m.contains("timings_s")) return m["timings_s"].dump();
  } catch (const std::exception&) {
  }
  return {};
}

}  // namespace

MemoryGate::MemoryGate(double budget_bytes) : budget_(budget_bytes > 0 ? budget_bytes : 0.9 * physicalMemoryBytes()) {}

double MemoryGate::reservedBytes() const {
  std::lock_guard lock(mutex_);
  return reserved_;
}

bool MemoryGate::acquire(double bytes, const std::function<bool()>& keep_waiting) {
  std::unique_lock lock(mutex_);
  for (;;) {
    if (reserved_ == 0 || reserved_ + bytes <= budget_) {
      reserved_ += bytes;
      return true;
    }
    if (keep_waiting && !keep_waiting()) return false;
    freed_.wait_for(lock, std::chrono::milliseconds(200));
  }
}

void MemoryGate::release(double bytes) {
  {
    std::lock_guard lock(mutex_);
    reserved_ = std::max(0.0, reserved_ - bytes);
  }
  freed_.notify_all();
}

void validate(const WorkerPoolOptions& o, const std::string& path) {
  if (o.workers < 1 || o.workers > 256) throw InputError(path + ".workers = " + std::to_string(o.workers) + " must be 1 to 256");
  if (!(o.time_limit_s > 0)) throw InputError(path + ".time_limit_s = " + formatNumber(o.time_limit_s) + " must be positive");
  if (!(o.heartbeat_s > 0)) throw InputError(path + ".heartbeat_s = " + formatNumber(o.heartbeat_s) + " must be positive");
  if (!(o.shutdown_grace_s >= 0)) throw InputError(path + ".shutdown_grace_s = " + formatNumber(o.shutdown_grace_s) + " must be >= 0");
  if (!(o.memory_budget_bytes >= 0)) throw InputError(path + ".memory_budget_bytes must be >= 0");
  if (!(o.retry_backoff_s >= 0) || !std::isfinite(o.retry_backoff_s))
    throw InputError("--retry-backoff-s = " + formatNumber(o.retry_backoff_s) + " must be 0 or more");
  if (o.max_attempts < 1) throw InputError("--max-deliveries = " + std::to_string(o.max_attempts) + " must be at least 1");
}

namespace {
// Below this much free space a failed write counts as the disk being full.
constexpr double kFullDiskBytes = 4.0 * 1024 * 1024;
double freeDiskBytes(const fs::path& folder) {
  struct statvfs v {};
  if (::statvfs(folder.c_str(), &v) != 0) return 1e300;
  return double(v.f_bavail) * double(v.f_frsize);
}
}  // namespace

JobOutcome runServerJob(const fs::path& data_dir, const JobRecord& record, const JobControl& control) {
  const JobPaths paths = JobPaths::of(data_dir, record.id);
  JobOutcome out;
  // A second delivery of a job whose result is complete: that result stands (at least once delivery,
  // one result).
  std::error_code ec;
  if (fs::exists(paths.result / "metrics.json", ec)) {
    out.state = JobState::Done;
    out.reused = true;
    out.timings_json = readTimings(paths.result / "metrics.json");
    return out;
  }
  auto start = Clock::now();  // restarts once admitted: waiting for memory is not the job's time
  enum class Stop { None, Cancel, TimeLimit, Shutdown } why = Stop::None;
  double reserved = 0;
  std::string last_stage;
  try {
    const design::DesignJob job = design::parseDesignJob(resolveJobFiles(record.job_json, paths), "job.json");
    const Progress progress = [&](std::string_view stage, double fraction) {
      last_stage = std::string(stage);
      if (control.progress) control.progress(last_stage, fraction);
      if (control.cancel_requested && control.cancel_requested()) why = Stop::Cancel;
      else if (secondsSince(start) > control.time_limit_s) why = Stop::TimeLimit;
      else if (control.stopping && control.stopping()) why = Stop::Shutdown;
      return why == Stop::None;
    };
    const design::ResourceGate gate = [&](const design::ResourceEstimate& e, double area_mm2) {
      if (!control.gate) return design::checkResources(job, area_mm2);
      design::checkResources(job, area_mm2, control.gate->budgetBytes());
      if (e.solid_seconds > control.time_limit_s)
        throw InputError("job.json: its solid alone needs about " + formatNumber(std::round(e.solid_seconds)) +
                         " s (solid.voxel_size_mm = " + formatNumber(job.structural.solid.voxel_size_mm) + " on " +
                         formatNumber(std::round(area_mm2)) + " mm^2), over the server's time limit of " +
                         formatNumber(control.time_limit_s) + " s");
      if (!control.gate->acquire(e.peak_memory_bytes, [&] { return progress("waiting for memory", 0); }))
        throw Cancelled("waiting for memory");
      reserved = e.peak_memory_bytes;
      start = Clock::now();
      if (control.progress) control.progress("admitted, " + gigabytes(e.peak_memory_bytes) + " reserved", 0);
    };
    fs::create_directories(paths.dir);
    OutputFolder folder(paths.result);
    design::DesignResult result = design::runDesign(job, progress, gate);
    try {
      design::writeDesignFolder(result, folder);
    } catch (const Cancelled&) {
      throw;
    } catch (const std::exception& e) {
      // The staging folder still holds what was written (OutputFolder removes it only when it goes):
      // a disk that is full now is why the write failed, whichever writer (STL, 3MF, VDB) reported it.
      if (freeDiskBytes(paths.dir) < kFullDiskBytes)
        throw TransientError(std::string("the data folder's disk is full while writing the result: ") + e.what());
      throw;
    }
    out.state = JobState::Done;
    out.timings_json = readTimings(paths.result / "metrics.json");
    if (control.render_previews) {
      if (control.progress) control.progress("previews", 0);
      try {
        OutputFolder previews(paths.previews, {"C.png"});
        control.render_previews(paths.result, previews.staging());
        previews.commit();
      } catch (const std::exception& e) {
        out.warnings.push_back(std::string("previews: ") + e.what());
      }
    }
  } catch (const Cancelled& e) {
    switch (why) {
      case Stop::Cancel:
        out.state = JobState::Cancelled;
        out.error = "cancelled during " + last_stage;
        break;
      case Stop::TimeLimit:
        out.state = JobState::Failed;
        out.error = "time limit of " + formatNumber(control.time_limit_s) + " s exceeded during " + last_stage;
        break;
      case Stop::Shutdown:
        out.state = JobState::Queued;
        out.error = "stopped by a shutdown during " + last_stage;
        break;
      case Stop::None:
        out.state = JobState::Failed;
        out.error = e.what();
        break;
    }
  } catch (const std::exception& e) {
    out.state = JobState::Failed;
    out.error = e.what();
    out.retryable = retryableFailure(std::current_exception());
  }
  if (reserved > 0) control.gate->release(reserved);
  return out;
}

bool retryableFailure(std::exception_ptr error) {
  try {
    std::rethrow_exception(error);
  } catch (const FolderBusyError&) {
    return true;
  } catch (const TransientError&) {
    return true;
  } catch (const Error&) {
    return false;  // InputError and castforge's own: deterministic
  } catch (const std::bad_alloc&) {
    return true;
  } catch (const std::system_error& e) {  // std::filesystem::filesystem_error too
    return e.code().category() == std::generic_category() || e.code().category() == std::system_category()
               ? isTransientErrno(e.code().value())
               : false;
  } catch (...) {
    return false;
  }
}

WorkerPool::WorkerPool(JobQueue& queue, fs::path data_dir, WorkerPoolOptions options)
    : queue_(queue), data_(std::move(data_dir)), o_(std::move(options)), gate_(o_.memory_budget_bytes) {
  validate(o_, "workers");
  for (std::size_t i = 0; i < o_.workers; ++i) queue_.heartbeat(o_.name + "/" + std::to_string(i));
  for (std::size_t i = 0; i < o_.workers; ++i) threads_.emplace_back([this, i] { work(i); });
  heartbeat_ = std::thread([this] {
    std::unique_lock lock(stop_mutex_);
    while (!stop_cv_.wait_for(lock, std::chrono::duration<double>(o_.heartbeat_s), [this] { return stop_heartbeat_.load(); })) {
      lock.unlock();
      for (std::size_t i = 0; i < o_.workers; ++i) {
        try {
          queue_.heartbeat(o_.name + "/" + std::to_string(i));
        } catch (const std::exception& e) {
          if (o_.log) o_.log(std::string("heartbeat failed: ") + e.what());
        }
      }
      lock.lock();
    }
  });
}

WorkerPool::~WorkerPool() { stop(); }

void WorkerPool::stop() {
  if (threads_.empty() && !heartbeat_.joinable()) return;
  stop_claims_ = true;
  if (running_ > 0 && o_.log)
    o_.log(std::to_string(running_.load()) + " job(s) running: " + formatNumber(o_.shutdown_grace_s) + " s to finish, then back to the queue");
  const auto until = Clock::now() + std::chrono::duration<double>(o_.shutdown_grace_s);
  while (running_ > 0 && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  stop_jobs_ = true;
  for (auto& t : threads_) t.join();
  threads_.clear();
  // Heartbeats go on until the last job was finished or released: a job still writing its folder
  // must not look abandoned to other workers.
  {
    std::lock_guard lock(stop_mutex_);
    stop_heartbeat_ = true;
  }
  stop_cv_.notify_all();
  if (heartbeat_.joinable()) heartbeat_.join();
}

void WorkerPool::work(std::size_t index) {
  const std::string worker = o_.name + "/" + std::to_string(index);
  const auto log = [&](const std::string& line) {
    if (o_.log) o_.log(line);
  };
  while (!stop_claims_) {
    std::optional<JobRecord> job;
    try {
      job = queue_.claim(worker, 1.0);
    } catch (const std::exception& e) {
      log(worker + ": cannot claim a job: " + e.what());
      std::this_thread::sleep_for(std::chrono::seconds(1));
      continue;
    }
    if (!job) continue;
    ++running_;
    log("job " + job->id + " started on " + worker + " (attempt " + std::to_string(job->attempts) + ")");
    const auto start = Clock::now();
    auto last_write = Clock::now() - std::chrono::hours(1), last_cancel_check = last_write;
    std::string last_stage;
    bool cancel = false;
    JobControl control;
    control.time_limit_s = o_.time_limit_s;
    control.gate = &gate_;
    control.render_previews = o_.render_previews;
    control.stopping = [this] { return stop_jobs_.load(); };
    control.progress = [&](const std::string& stage, double fraction) {
      if (stage == last_stage && secondsSince(last_write) < o_.progress_interval_s) return;
      last_stage = stage;
      last_write = Clock::now();
      try {
        queue_.progress(job->id, stage, fraction);
      } catch (const std::exception& e) {
        log("job " + job->id + ": progress not recorded: " + e.what());
      }
    };
    control.cancel_requested = [&] {
      if (secondsSince(last_cancel_check) < 1.0) return cancel;
      last_cancel_check = Clock::now();
      try {
        cancel = queue_.cancelRequested(job->id);
      } catch (const std::exception&) {
      }
      return cancel;
    };
    const JobOutcome outcome = runServerJob(data_, *job, control);
    const std::string took = formatNumber(std::round(secondsSince(start) * 10) / 10) + " s";
    try {
      if (outcome.state == JobState::Queued) {
        queue_.release(job->id);
        log("job " + job->id + " back in the queue after " + took + " (" + outcome.error + ")");
      } else if (outcome.retryable && job->attempts < o_.max_attempts) {
        const double delay = std::min(300.0, o_.retry_backoff_s * std::pow(2.0, job->attempts - 1));
        queue_.retry(job->id, outcome.error, delay);
        log("job " + job->id + " failed on " + worker + " after " + took + " for a passing reason, runs again in " + formatNumber(delay) +
            " s (attempt " + std::to_string(job->attempts) + " of " + std::to_string(o_.max_attempts) + "): " + outcome.error);
      } else if (outcome.retryable) {
        const std::string error = "dead-lettered after " + std::to_string(job->attempts) + " attempts: " + outcome.error;
        queue_.deadLetter(job->id, error);
        log("job " + job->id + " " + error);
      } else {
        for (const std::string& w : outcome.warnings) log("job " + job->id + ": " + w);
        queue_.finish(job->id, outcome.state, outcome.error, outcome.timings_json);
        log("job " + job->id + " " + jobStateName(outcome.state) + " on " + worker + " in " + took +
            (outcome.reused ? " (its result was complete already)" : "") + (outcome.error.empty() ? "" : ": " + outcome.error));
      }
    } catch (const std::exception& e) {
      log("job " + job->id + ": its end state was not recorded (it will be delivered again): " + e.what());
    }
    --running_;
  }
}

}  // namespace castforge::server
