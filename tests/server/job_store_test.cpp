// The design server's persistent job queue (issue 19): order, restart recovery, concurrent claims,
// cancellation, idempotent submission.

#include "server/job_store.h"

#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "core/error.h"
#include "server/job_queue.h"
#include "server/server_support.h"
#include "support/test_support.h"

namespace castforge::server {
namespace {

namespace fs = std::filesystem;

fs::path freshDatabase(const std::string& name) {
  const fs::path dir = test::scratchDir(name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir / "jobs.sqlite";
}

TEST(JobStore, runs_jobs_in_submission_order_and_keeps_their_state) {
  JobStore store(freshDatabase("job_store_order"));
  const std::string a = store.enqueue(R"({"n": 1})"), b = store.enqueue(R"({"n": 2})");
  EXPECT_EQ(a.size(), 32u);
  EXPECT_NE(a, b);
  auto first = store.claim("w1");
  ASSERT_TRUE(first);
  EXPECT_EQ(first->id, a);
  EXPECT_EQ(first->state, JobState::Running);
  EXPECT_EQ(first->job_json, R"({"n": 1})");
  EXPECT_EQ(first->attempts, 1);
  store.progress(a, "thermal mapping", 0.5);
  EXPECT_EQ(store.get(a)->stage, "thermal mapping");
  EXPECT_DOUBLE_EQ(store.get(a)->fraction, 0.5);
  EXPECT_TRUE(store.finish(a, JobState::Done));
  EXPECT_FALSE(store.finish(a, JobState::Failed, "twice"));  // already finished
  auto second = store.claim("w1");
  ASSERT_TRUE(second);
  EXPECT_EQ(second->id, b);
  EXPECT_TRUE(store.finish(b, JobState::Failed, "input.mesh: no such file"));
  EXPECT_FALSE(store.claim("w1"));
  EXPECT_EQ(store.get(b)->error, "input.mesh: no such file");
  EXPECT_GT(store.get(b)->finished_s, 0);
  const auto counts = store.counts();
  EXPECT_EQ(counts.at(JobState::Done), 1u);
  EXPECT_EQ(counts.at(JobState::Failed), 1u);
  EXPECT_EQ(counts.at(JobState::Queued), 0u);
  EXPECT_FALSE(store.get("no-such-id"));
}

TEST(JobStore, a_restart_runs_the_jobs_that_were_running_again) {
  const fs::path db = freshDatabase("job_store_restart");
  std::string running, queued;
  {
    JobStore store(db);
    running = store.enqueue("{}");
    queued = store.enqueue("{}");
    ASSERT_EQ(store.claim("w1")->id, running);
  }  // the server stops with one job running, one queued
  JobStore store(db);
  EXPECT_EQ(store.requeueRunning(), 1u);
  EXPECT_EQ(store.get(running)->state, JobState::Queued);
  auto again = store.claim("w2");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->id, running);  // its place in the queue is kept
  EXPECT_EQ(again->attempts, 2);
  EXPECT_EQ(store.claim("w2")->id, queued);
  EXPECT_EQ(store.ids(), (std::vector<std::string>{running, queued}));
}

TEST(JobStore, concurrent_workers_never_claim_a_job_twice) {
  const fs::path db = freshDatabase("job_store_concurrent");
  std::set<std::string> submitted;
  {
    JobStore store(db);
    for (int i = 0; i < 60; ++i) submitted.insert(store.enqueue("{}"));
  }
  std::mutex mutex;
  std::vector<std::string> claimed;
  std::vector<std::thread> workers;
  for (int w = 0; w < 4; ++w)
    workers.emplace_back([&, w] {
      JobStore store(db);  // each its own connection, as separate processes would have
      while (auto job = store.claim("w" + std::to_string(w))) {
        store.finish(job->id, JobState::Done);
        std::lock_guard lock(mutex);
        claimed.push_back(job->id);
      }
    });
  for (auto& t : workers) t.join();
  std::set<std::string> unique(claimed.begin(), claimed.end());
  EXPECT_EQ(claimed.size(), 60u);
  EXPECT_EQ(unique, submitted);
  EXPECT_EQ(JobStore(db).counts().at(JobState::Done), 60u);
}

TEST(JobStore, cancels_queued_jobs_at_once_and_asks_running_ones_to_stop) {
  JobStore store(freshDatabase("job_store_cancel"));
  const std::string a = store.enqueue("{}"), b = store.enqueue("{}");
  ASSERT_EQ(store.claim("w")->id, a);
  EXPECT_TRUE(store.cancel(b));
  EXPECT_EQ(store.get(b)->state, JobState::Cancelled);
  EXPECT_FALSE(store.claim("w"));  // the cancelled job is not run
  EXPECT_FALSE(store.cancelRequested(a));
  EXPECT_TRUE(store.cancel(a));
  EXPECT_TRUE(store.cancelRequested(a));
  EXPECT_EQ(store.get(a)->state, JobState::Running);  // its worker stops it within a stage
  EXPECT_TRUE(store.finish(a, JobState::Cancelled, "cancelled during thermal mapping"));
  EXPECT_FALSE(store.cancel(a));
  EXPECT_FALSE(store.cancel("unknown"));
}

TEST(JobStore, a_job_submitted_twice_under_one_id_is_queued_once) {
  JobStore store(freshDatabase("job_store_idempotent"));
  EXPECT_TRUE(store.enqueue("job-7", "{}"));
  EXPECT_FALSE(store.enqueue("job-7", R"({"other": true})"));
  EXPECT_EQ(store.get("job-7")->job_json, "{}");
  EXPECT_EQ(store.counts().at(JobState::Queued), 1u);
}

TEST(JobStore, refuses_a_file_that_is_not_a_job_database) {
  const fs::path db = freshDatabase("job_store_bad");
  std::ofstream(db) << "not a database, just text that is long enough to be read as a header .....";
  EXPECT_THROW(JobStore store(db), Error);
  EXPECT_THROW(parseJobState("sleeping"), InputError);
  EXPECT_EQ(parseJobState("cancelled"), JobState::Cancelled);
}


// Both queues behind JobQueue: a retried job is not claimed before its delay and keeps counting its
// attempts; a dead letter ends it as failed; remove() forgets only ended jobs (issue 30).
void retryDeadLetterAndRemove(JobQueue& q, const std::string& prefix) {
  SCOPED_TRACE(prefix);
  const std::string a = newJobId(), b = newJobId();
  q.submit(a, "{}", "clinic-a");
  q.submit(b, "{}", "clinic-a");
  auto first = q.claim(prefix + "/0", 2.0);
  ASSERT_TRUE(first);
  ASSERT_EQ(first->id, a);
  EXPECT_EQ(q.get(a)->owner, "clinic-a");
  EXPECT_FALSE(q.remove(a)) << "a running job is not removed";
  q.retry(a, "disk full", 1.0);
  EXPECT_EQ(q.get(a)->state, JobState::Queued);
  EXPECT_EQ(q.get(a)->error, "disk full");
  // Within the delay only b is claimable.
  auto second = q.claim(prefix + "/0", 0.3);
  ASSERT_TRUE(second);
  EXPECT_EQ(second->id, b);
  EXPECT_FALSE(q.claim(prefix + "/0", 0.2)) << "claimed before its delay passed";
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  auto again = q.claim(prefix + "/0", 2.0);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->id, a);
  EXPECT_EQ(again->attempts, 2);
  q.deadLetter(a, "dead-lettered after 2 attempts: disk full");
  EXPECT_EQ(q.get(a)->state, JobState::Failed);
  EXPECT_EQ(q.get(a)->error, "dead-lettered after 2 attempts: disk full");
  q.finish(b, JobState::Done, "", "");
  const auto ended = q.endedBefore(1e18, 10);
  EXPECT_EQ(std::set<std::string>(ended.begin(), ended.end()), (std::set<std::string>{a, b}));
  EXPECT_TRUE(q.remove(a));
  EXPECT_FALSE(q.get(a));
  EXPECT_FALSE(q.remove(a));
  EXPECT_EQ(q.counts()[JobState::Failed], 0u);
}

TEST(JobQueue, retries_wait_their_delay_dead_letters_fail_and_ended_jobs_are_removed_on_both_queues) {
  {
    auto local = openLocalQueue(freshDatabase("queue_retry_local"));
    retryDeadLetterAndRemove(*local, "local");
  }
  if (test::testRedis().empty()) GTEST_SKIP() << "CASTFORGE_TEST_REDIS is unset: the Redis half skipped (castforge.sh test sets it)";
  RedisQueueOptions o = parseRedisUrl("redis://" + test::testRedis() + "/castforge-test-retry-" + std::to_string(::getpid()), "redis");
  auto redis = openRedisQueue(o);
  retryDeadLetterAndRemove(*redis, "redis");
}

}  // namespace
}  // namespace castforge::server
