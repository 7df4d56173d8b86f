// The scale-out queue: Redis Streams (docs/server.md "Many machines"). serve XADDs each job's id to
// the stream; workers read it with XREADGROUP in one consumer group and XACK it once the job has an
// end state. A running job's worker renews its pending entry (XCLAIM ... JUSTID) with every heartbeat;
// an entry idle for longer than claim_idle_s belongs to a dead worker and is taken over with
// XAUTOCLAIM; one delivered more than max_deliveries times goes to "<stream>:dead" with its last error.
//
// Keys (all under the stream's name S):
//   S               stream of {id}                     S:job:<id>     hash: state, job, stage, fraction,
//   S:state:<state> set of ids per state (counts)                     error, worker, attempts, cancel, ...
//   S:dead          dead-letter stream {id, error, deliveries}
//   S:workers       sorted set worker -> last heartbeat (Unix ms)   S:timings  list of done jobs' timings_s
// Every state change is one Lua script, so the hash and the state sets never disagree.

#include <hiredis/hiredis.h>

#include <algorithm>
#include <chrono>
#include <mutex>

#include "core/error.h"
#include "server/job_queue.h"

namespace castforge::server {

namespace {

double unixNow() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }
std::string number(double v) {
  char text[64];
  std::snprintf(text, sizeof text, "%.6f", v);
  return text;
}

struct ReplyDeleter {
  void operator()(redisReply* r) const { freeReplyObject(r); }
};
using Reply = std::unique_ptr<redisReply, ReplyDeleter>;

std::string str(const redisReply* r) {
  if (!r || (r->type != REDIS_REPLY_STRING && r->type != REDIS_REPLY_STATUS)) return {};
  return std::string(r->str, r->len);
}

// One connection; reconnects once when the link broke.
class Connection {
 public:
  Connection(std::string host, int port, std::string password) : host_(std::move(host)), port_(port), password_(std::move(password)) {
    connect();
  }
  ~Connection() {
    if (c_) redisFree(c_);
  }
  Reply run(const std::vector<std::string>& args, bool allow_error = false) {
    for (int attempt = 0;; ++attempt) {
      std::vector<const char*> argv;
      std::vector<size_t> lengths;
      for (const auto& a : args) {
        argv.push_back(a.data());
        lengths.push_back(a.size());
      }
      Reply r(static_cast<redisReply*>(redisCommandArgv(c_, int(args.size()), argv.data(), lengths.data())));
      if (!r) {
        const std::string why = c_->errstr;
        if (attempt == 0) {
          connect();
          continue;
        }
        throw Error("redis " + host_ + ":" + std::to_string(port_) + ": " + args[0] + ": " + why);
      }
      if (r->type == REDIS_REPLY_ERROR && !allow_error)
        throw Error("redis " + host_ + ":" + std::to_string(port_) + ": " + args[0] + ": " + std::string(r->str, r->len));
      return r;
    }
  }

 private:
  void connect() {
    if (c_) redisFree(c_);
    c_ = redisConnectWithTimeout(host_.c_str(), port_, timeval{5, 0});
    if (!c_ || c_->err) {
      const std::string why = c_ ? c_->errstr : "out of memory";
      throw Error("redis " + host_ + ":" + std::to_string(port_) + ": cannot connect: " + why);
    }
    // A half-open link fails a command after 30 s instead of blocking its caller (XREADGROUP's BLOCK
    // is at most a second).
    redisSetTimeout(c_, timeval{30, 0});
    if (!password_.empty()) {
      Reply r(static_cast<redisReply*>(redisCommand(c_, "AUTH %b", password_.data(), password_.size())));
      if (!r || r->type == REDIS_REPLY_ERROR)
        throw Error("redis " + host_ + ":" + std::to_string(port_) + ": AUTH refused: " + (r ? std::string(r->str, r->len) : std::string(c_->errstr)) +
                    " (--redis-password-file)");
    }
  }
  std::string host_;
  int port_;
  std::string password_;
  redisContext* c_ = nullptr;
};

constexpr const char* kSubmit = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[2]
if redis.call('EXISTS', h) == 1 then return 0 end
redis.call('HSET', h, 'state', 'queued', 'job', ARGV[3], 'submitted', ARGV[4], 'attempts', 0, 'stage', '',
           'fraction', 0, 'error', '', 'worker', '', 'cancel', 0, 'started', 0, 'finished', 0, 'timings', '',
           'owner', ARGV[5])
redis.call('SADD', ARGV[1] .. ':state:queued', ARGV[2])
redis.call('XADD', ARGV[1], '*', 'id', ARGV[2])
return 1)lua";

// ARGV: prefix, id, worker, now. Returns run | finished | cancelled | gone.
constexpr const char* kStart = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[2]
local state = redis.call('HGET', h, 'state')
if not state then return 'gone' end
if state == 'done' or state == 'failed' or state == 'cancelled' then return 'finished' end
if redis.call('HGET', h, 'cancel') == '1' then
  redis.call('SMOVE', ARGV[1] .. ':state:' .. state, ARGV[1] .. ':state:cancelled', ARGV[2])
  redis.call('HSET', h, 'state', 'cancelled', 'error', 'cancelled', 'finished', ARGV[4])
  return 'cancelled'
end
redis.call('SMOVE', ARGV[1] .. ':state:' .. state, ARGV[1] .. ':state:running', ARGV[2])
redis.call('HSET', h, 'state', 'running', 'worker', ARGV[3], 'started', ARGV[4], 'stage', '', 'fraction', 0)
redis.call('HINCRBY', h, 'attempts', 1)
return 'run')lua";

// ARGV: prefix, id, state, error, now, timings. An end state is final (a second finish changes
// nothing), except that done replaces failed.
constexpr const char* kFinish = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[2]
local state = redis.call('HGET', h, 'state')
if not state or state == 'done' or state == 'cancelled' then return 0 end
-- A job run twice (taken over from a worker that was alive after all) may have its second run fail on
-- the first one's result folder: the first run's done still wins over that failure.
if state == 'failed' and ARGV[3] ~= 'done' then return 0 end
redis.call('SMOVE', ARGV[1] .. ':state:' .. state, ARGV[1] .. ':state:' .. ARGV[3], ARGV[2])
redis.call('HSET', h, 'state', ARGV[3], 'error', ARGV[4], 'finished', ARGV[5], 'timings', ARGV[6])
if ARGV[3] == 'done' and ARGV[6] ~= '' then
  redis.call('RPUSH', ARGV[1] .. ':timings', ARGV[6])
  redis.call('LTRIM', ARGV[1] .. ':timings', -10000, -1)
end
return 1)lua";

// ARGV: prefix, id, now. 1: cancelled (queued) or marked (running); 0: unknown or finished.
constexpr const char* kCancel = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[2]
local state = redis.call('HGET', h, 'state')
if state == 'queued' then
  redis.call('SMOVE', ARGV[1] .. ':state:queued', ARGV[1] .. ':state:cancelled', ARGV[2])
  redis.call('HSET', h, 'state', 'cancelled', 'error', 'cancelled before it started', 'finished', ARGV[3])
  return 1
end
if state == 'running' then
  redis.call('HSET', h, 'cancel', 1)
  return 1
end
return 0)lua";

// ARGV: prefix, group, id, entry, worker. Back to queued under a fresh entry (its deliveries start
// again), only by the worker the job runs on: one that took it over keeps it.
constexpr const char* kRelease = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[3]
if redis.call('HGET', h, 'state') ~= 'running' or redis.call('HGET', h, 'worker') ~= ARGV[5] then return 0 end
redis.call('SMOVE', ARGV[1] .. ':state:running', ARGV[1] .. ':state:queued', ARGV[3])
redis.call('HSET', h, 'state', 'queued', 'worker', '', 'stage', '', 'fraction', 0)
redis.call('XADD', ARGV[1], '*', 'id', ARGV[3])
redis.call('XACK', ARGV[1], ARGV[2], ARGV[4])
redis.call('XDEL', ARGV[1], ARGV[4])
return 1)lua";

// ARGV: prefix, group, id, entry, deliveries, now, error.
constexpr const char* kDeadLetter = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[3]
local state = redis.call('HGET', h, 'state')
if state and state ~= 'done' and state ~= 'failed' and state ~= 'cancelled' then
  redis.call('SMOVE', ARGV[1] .. ':state:' .. state, ARGV[1] .. ':state:failed', ARGV[3])
  redis.call('HSET', h, 'state', 'failed', 'error', ARGV[7], 'finished', ARGV[6])
end
redis.call('XADD', ARGV[1] .. ':dead', '*', 'id', ARGV[3], 'error', ARGV[7], 'deliveries', ARGV[5])
redis.call('XACK', ARGV[1], ARGV[2], ARGV[4])
redis.call('XDEL', ARGV[1], ARGV[4])
return 1)lua";

// ARGV: prefix, group, id, entry, worker, due (ms), error. Back to queued, but delivered again only
// once `due` has passed (promoted by kPromote), keeping the error; only by the worker it runs on.
constexpr const char* kRetry = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[3]
if redis.call('HGET', h, 'state') ~= 'running' or redis.call('HGET', h, 'worker') ~= ARGV[5] then return 0 end
redis.call('SMOVE', ARGV[1] .. ':state:running', ARGV[1] .. ':state:queued', ARGV[3])
redis.call('HSET', h, 'state', 'queued', 'worker', '', 'stage', '', 'fraction', 0, 'error', ARGV[7])
redis.call('ZADD', ARGV[1] .. ':delayed', ARGV[6], ARGV[3])
redis.call('XACK', ARGV[1], ARGV[2], ARGV[4])
redis.call('XDEL', ARGV[1], ARGV[4])
return 1)lua";

// ARGV: prefix, now (ms). Retried jobs whose time has come go back on the stream.
constexpr const char* kPromote = R"lua(
local due = redis.call('ZRANGEBYSCORE', ARGV[1] .. ':delayed', '-inf', ARGV[2], 'LIMIT', 0, 100)
for _, id in ipairs(due) do
  redis.call('ZREM', ARGV[1] .. ':delayed', id)
  if redis.call('HGET', ARGV[1] .. ':job:' .. id, 'state') == 'queued' then redis.call('XADD', ARGV[1], '*', 'id', id) end
end
return #due)lua";

// ARGV: prefix, id. 1: an ended job's hash and state-set entry removed; 0: unknown or not ended.
constexpr const char* kRemove = R"lua(
local h = ARGV[1] .. ':job:' .. ARGV[2]
local state = redis.call('HGET', h, 'state')
if state ~= 'done' and state ~= 'failed' and state ~= 'cancelled' then return 0 end
redis.call('SREM', ARGV[1] .. ':state:' .. state, ARGV[2])
redis.call('DEL', h)
return 1)lua";

constexpr const char* kStates[] = {"queued", "running", "done", "failed", "cancelled"};

class RedisQueue final : public JobQueue {
 public:
  explicit RedisQueue(const RedisQueueOptions& o)
      : o_(o), link_(o.host, o.port, o.password), blocking_(o.host, o.port, o.password) {
    createGroup();
  }
  // The group reads the stream from its start, so jobs added before any worker existed are delivered.
  // Also after a Redis that lost its data (a restart without persistence, a FLUSHALL): the workers'
  // reads answer NOGROUP, and the group is made again (the jobs queued before are gone with it).
  void createGroup() {
    Reply r = link_.run({"XGROUP", "CREATE", o_.stream, o_.group, "0", "MKSTREAM"}, true);
    if (r->type == REDIS_REPLY_ERROR && std::string(r->str, r->len).find("BUSYGROUP") == std::string::npos)
      throw Error("redis: XGROUP CREATE " + o_.stream + ": " + std::string(r->str, r->len));
  }
  std::string problem() override {
    std::lock_guard lock(mutex_);
    Reply r = link_.run({"XINFO", "GROUPS", o_.stream}, true);
    bool found = false;
    for (size_t i = 0; r->type == REDIS_REPLY_ARRAY && i < r->elements; ++i) {
      const redisReply* g = r->element[i];
      for (size_t k = 0; k + 1 < g->elements; k += 2)
        if (str(g->element[k]) == "name" && str(g->element[k + 1]) == o_.group) found = true;
    }
    if (found) return {};
    return "the consumer group " + o_.group + " of " + o_.stream +
           " is missing: Redis lost its data (restarted without persistence, or flushed); jobs queued before are lost, the workers make the group again";
  }
  std::string name() const override { return "redis://" + o_.host + ":" + std::to_string(o_.port) + "/" + o_.stream; }

  void submit(const std::string& id, const std::string& job_json, const std::string& owner) override {
    std::lock_guard lock(mutex_);
    link_.run({"EVAL", kSubmit, "0", o_.stream, id, job_json, number(unixNow()), owner});
  }
  std::optional<JobRecord> get(const std::string& id) override {
    std::lock_guard lock(mutex_);
    return fetch(id);
  }
  // HGETALL of the job's hash; the caller holds mutex_.
  std::optional<JobRecord> fetch(const std::string& id) {
    Reply r = link_.run({"HGETALL", o_.stream + ":job:" + id});
    if (r->type != REDIS_REPLY_ARRAY || r->elements == 0) return std::nullopt;
    std::map<std::string, std::string> f;
    for (size_t i = 0; i + 1 < r->elements; i += 2) f[str(r->element[i])] = str(r->element[i + 1]);
    JobRecord j;
    j.id = id;
    j.state = parseJobState(f["state"]);
    j.job_json = f["job"];
    j.stage = f["stage"];
    j.fraction = std::atof(f["fraction"].c_str());
    j.error = f["error"];
    j.worker = f["worker"];
    j.attempts = std::atoi(f["attempts"].c_str());
    j.cancel_requested = f["cancel"] == "1";
    j.submitted_s = std::atof(f["submitted"].c_str());
    j.started_s = std::atof(f["started"].c_str());
    j.finished_s = std::atof(f["finished"].c_str());
    j.timings_json = f["timings"];
    j.owner = f["owner"];
    return j;
  }
  bool cancel(const std::string& id) override {
    std::lock_guard lock(mutex_);
    Reply r = link_.run({"EVAL", kCancel, "0", o_.stream, id, number(unixNow())});
    return r->type == REDIS_REPLY_INTEGER && r->integer == 1;
  }
  std::map<JobState, std::size_t> counts() override {
    std::lock_guard lock(mutex_);
    std::map<JobState, std::size_t> out;
    for (int i = 0; i < 5; ++i) out[JobState(i)] = std::size_t(link_.run({"SCARD", o_.stream + ":state:" + kStates[i]})->integer);
    return out;
  }
  bool remove(const std::string& id) override {
    std::lock_guard lock(mutex_);
    Reply r = link_.run({"EVAL", kRemove, "0", o_.stream, id});
    return r->type == REDIS_REPLY_INTEGER && r->integer == 1;
  }
  std::vector<std::string> endedBefore(double unix_s, std::size_t limit) override {
    std::lock_guard lock(mutex_);
    std::vector<std::string> out;
    for (const char* state : {"done", "failed", "cancelled"}) {
      std::string cursor = "0";
      do {
        Reply r = link_.run({"SSCAN", o_.stream + ":state:" + state, cursor, "COUNT", "500"});
        if (r->type != REDIS_REPLY_ARRAY || r->elements != 2) break;
        cursor = str(r->element[0]);
        const redisReply* ids = r->element[1];
        for (size_t i = 0; i < ids->elements && out.size() < limit; ++i) {
          const std::string id = str(ids->element[i]);
          Reply f = link_.run({"HGET", o_.stream + ":job:" + id, "finished"});
          if (f->type == REDIS_REPLY_STRING && std::atof(str(f.get()).c_str()) < unix_s) out.push_back(id);
        }
      } while (cursor != "0" && out.size() < limit);
    }
    // The dead-letter stream keeps the last 10000 letters.
    link_.run({"XTRIM", o_.stream + ":dead", "MAXLEN", "~", "10000"});
    return out;
  }
  std::size_t workersAlive(double within_s) override {
    std::lock_guard lock(mutex_);
    const double since_ms = (unixNow() - within_s) * 1000;
    return std::size_t(link_.run({"ZCOUNT", o_.stream + ":workers", number(since_ms), "+inf"})->integer);
  }
  std::vector<std::string> finishedTimings() override {
    std::lock_guard lock(mutex_);
    Reply r = link_.run({"LRANGE", o_.stream + ":timings", "0", "-1"});
    std::vector<std::string> out;
    for (size_t i = 0; r->type == REDIS_REPLY_ARRAY && i < r->elements; ++i) out.push_back(str(r->element[i]));
    return out;
  }

  std::optional<JobRecord> claim(const std::string& worker, double wait_s) override {
    try {
      return claimFrom(worker, wait_s);
    } catch (const Error& e) {
      if (std::string(e.what()).find("NOGROUP") == std::string::npos) throw;
      std::lock_guard lock(mutex_);
      createGroup();  // Redis lost the group (and the stream): make it again; the caller asks again
      return std::nullopt;
    }
  }
  std::optional<JobRecord> claimFrom(const std::string& worker, double wait_s) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(wait_s);
    std::lock_guard claim_lock(claim_mutex_);
    for (;;) {
      std::string entry, id;
      // 1. A dead worker's job, idle past claim_idle_s.
      {
        std::lock_guard lock(mutex_);
        link_.run({"EVAL", kPromote, "0", o_.stream, number(unixNow() * 1000)});
        // XAUTOCLAIM looks at COUNT x 10 pending entries per call: follow its cursor through the whole
        // pending list, or a dead worker's entry behind many live ones would never be reached.
        std::string cursor = "0-0";
        do {
          Reply r = link_.run({"XAUTOCLAIM", o_.stream, o_.group, worker, std::to_string(long(o_.claim_idle_s * 1000)), cursor, "COUNT", "1"});
          if (r->type != REDIS_REPLY_ARRAY || r->elements < 2) break;
          cursor = str(r->element[0]);
          if (r->element[1]->type == REDIS_REPLY_ARRAY && r->element[1]->elements > 0) parseEntry(r->element[1]->element[0], entry, id);
        } while (entry.empty() && !cursor.empty() && cursor != "0-0");
        if (!entry.empty()) {
          Reply p = link_.run({"XPENDING", o_.stream, o_.group, entry, entry, "1"});
          long long deliveries = 1;
          if (p->type == REDIS_REPLY_ARRAY && p->elements == 1 && p->element[0]->elements >= 4) deliveries = p->element[0]->element[3]->integer;
          if (deliveries > o_.max_deliveries) {
            const auto job = fetch(id);
            const std::string error = "delivered " + std::to_string(deliveries) + " times: its workers stopped while running it (last: " +
                                      (job ? job->worker : std::string("?")) + " in stage " + (job && !job->stage.empty() ? job->stage : std::string("?")) + ")";
            link_.run({"EVAL", kDeadLetter, "0", o_.stream, o_.group, id, entry, std::to_string(deliveries), number(unixNow()), error});
            continue;
          }
        }
      }
      // 2. A new job.
      if (entry.empty()) {
        const auto left = std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
        if (left <= 0) return std::nullopt;
        // At most 0.5 s per read, so that retried jobs whose delay ends meanwhile are promoted (step 1).
        Reply r = blocking_.run({"XREADGROUP", "GROUP", o_.group, worker, "COUNT", "1", "BLOCK",
                                 std::to_string(std::clamp(long(left * 1000), 1L, 500L)), "STREAMS", o_.stream, ">"});
        if (r->type == REDIS_REPLY_ARRAY && r->elements > 0 && r->element[0]->elements >= 2 && r->element[0]->element[1]->elements > 0)
          parseEntry(r->element[0]->element[1]->element[0], entry, id);
        if (entry.empty()) continue;
      }
      std::lock_guard lock(mutex_);
      if (!isJobId(id)) {
        // Not an entry serve wrote: its id is never used as a key or a path.
        acknowledge(entry);
        continue;
      }
      const std::string outcome = str(link_.run({"EVAL", kStart, "0", o_.stream, id, worker, number(unixNow())}).get());
      if (outcome != "run") {
        // A second delivery of a finished job (its worker died between the end state and XACK), or a
        // job cancelled while queued: nothing to run.
        acknowledge(entry);
        continue;
      }
      running_[id] = {entry, worker};
      return fetch(id);
    }
  }
  void progress(const std::string& id, const std::string& stage, double fraction) override {
    std::lock_guard lock(mutex_);
    link_.run({"HSET", o_.stream + ":job:" + id, "stage", stage, "fraction", number(fraction)});
  }
  bool cancelRequested(const std::string& id) override {
    std::lock_guard lock(mutex_);
    return str(link_.run({"HGET", o_.stream + ":job:" + id, "cancel"}).get()) == "1";
  }
  void finish(const std::string& id, JobState state, const std::string& error, const std::string& timings_json) override {
    std::lock_guard lock(mutex_);
    // Forgotten first: should the calls below fail, the heartbeats no longer renew the entry, so it
    // idles and another worker takes the job over.
    const auto running = takeRunning(id);
    link_.run({"EVAL", kFinish, "0", o_.stream, id, jobStateName(state), error, number(unixNow()), timings_json});
    if (running) acknowledge(running->entry);
  }
  void release(const std::string& id) override {
    std::lock_guard lock(mutex_);
    if (const auto running = takeRunning(id))
      link_.run({"EVAL", kRelease, "0", o_.stream, o_.group, id, running->entry, running->consumer});
  }
  void retry(const std::string& id, const std::string& error, double delay_s) override {
    std::lock_guard lock(mutex_);
    if (const auto running = takeRunning(id))
      link_.run({"EVAL", kRetry, "0", o_.stream, o_.group, id, running->entry, running->consumer, number((unixNow() + delay_s) * 1000), error});
  }
  void deadLetter(const std::string& id, const std::string& error) override {
    std::lock_guard lock(mutex_);
    const auto running = takeRunning(id);
    Reply attempts = link_.run({"HGET", o_.stream + ":job:" + id, "attempts"});
    link_.run({"EVAL", kDeadLetter, "0", o_.stream, o_.group, id, running ? running->entry : std::string("0-0"),
               attempts->type == REDIS_REPLY_STRING ? str(attempts.get()) : std::string("0"), number(unixNow()), error});
  }
  void heartbeat(const std::string& worker) override {
    std::lock_guard lock(mutex_);
    link_.run({"ZADD", o_.stream + ":workers", number(unixNow() * 1000), worker});
    // Workers silent for a day are gone (each start of a worker is a new name).
    link_.run({"ZREMRANGEBYSCORE", o_.stream + ":workers", "-inf", number((unixNow() - 86400) * 1000)});
    // Renew the pending entries of the jobs this worker runs: their idle time restarts, so no other
    // worker takes them over (JUSTID: the delivery count stays).
    for (const auto& [id, r] : running_)
      if (r.consumer == worker) link_.run({"XCLAIM", o_.stream, o_.group, r.consumer, "0", r.entry, "JUSTID"});
  }

 private:
  struct Running {
    std::string entry, consumer;
  };
  std::optional<Running> takeRunning(const std::string& id) {
    const auto it = running_.find(id);
    if (it == running_.end()) return std::nullopt;
    Running r = it->second;
    running_.erase(it);
    return r;
  }
  // XACK, then XDEL: an acknowledged entry is not needed again, so the stream does not grow.
  void acknowledge(const std::string& entry) {
    link_.run({"XACK", o_.stream, o_.group, entry});
    link_.run({"XDEL", o_.stream, entry});
  }
  static void parseEntry(const redisReply* e, std::string& entry, std::string& id) {
    if (!e || e->type != REDIS_REPLY_ARRAY || e->elements < 2) return;
    entry = str(e->element[0]);
    const redisReply* fields = e->element[1];
    for (size_t i = 0; fields && fields->type == REDIS_REPLY_ARRAY && i + 1 < fields->elements; i += 2)
      if (str(fields->element[i]) == "id") id = str(fields->element[i + 1]);
  }

  RedisQueueOptions o_;
  std::mutex mutex_, claim_mutex_;
  Connection link_, blocking_;  // blocking_: XREADGROUP's BLOCK alone, so progress calls never wait for it
  std::map<std::string, Running> running_;
};

}  // namespace

std::unique_ptr<JobQueue> openRedisQueue(const RedisQueueOptions& options) { return std::make_unique<RedisQueue>(options); }

}  // namespace castforge::server
