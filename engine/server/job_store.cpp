#include "server/job_store.h"

#include <sqlite3.h>

#include <chrono>
#include <mutex>
#include <random>

#include "core/error.h"

namespace castforge::server {

namespace {

constexpr const char* kStates[] = {"queued", "running", "done", "failed", "cancelled"};

double now() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }

}  // namespace

std::string newJobId() {
  static std::mutex mutex;
  static std::random_device device;
  std::lock_guard lock(mutex);
  static const char* hex = "0123456789abcdef";
  std::string id;
  for (int i = 0; i < 4; ++i) {
    uint32_t bits = device();
    for (int k = 0; k < 8; ++k, bits >>= 4) id += hex[bits & 15];
  }
  return id;
}

bool isJobId(std::string_view text) {
  if (text.size() != 32) return false;
  for (char c : text)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

const char* jobStateName(JobState state) { return kStates[int(state)]; }

JobState parseJobState(std::string_view text) {
  for (int i = 0; i < 5; ++i)
    if (text == kStates[i]) return JobState(i);
  throw InputError("job state '" + std::string(text) + "' (expected queued, running, done, failed or cancelled)");
}

struct JobStore::Impl {
  std::filesystem::path path;
  sqlite3* db = nullptr;
  std::mutex mutex;  // one connection, one statement at a time

  [[noreturn]] void fail(const std::string& what) const {
    throw Error(path.string() + ": " + what + ": " + (db ? sqlite3_errmsg(db) : "no database"));
  }
  void exec(const char* sql) {
    char* message = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &message) != SQLITE_OK) {
      const std::string text = message ? message : "?";
      sqlite3_free(message);
      throw Error(path.string() + ": " + text);
    }
  }

  // A prepared statement with positional text / real / int bindings, finalized on scope exit.
  struct Statement {
    Impl& store;
    sqlite3_stmt* stmt = nullptr;
    int next = 1;
    Statement(Impl& s, const char* sql) : store(s) {
      if (sqlite3_prepare_v2(store.db, sql, -1, &stmt, nullptr) != SQLITE_OK) store.fail("prepare");
    }
    ~Statement() { sqlite3_finalize(stmt); }
    Statement& text(const std::string& v) {
      sqlite3_bind_text(stmt, next++, v.c_str(), int(v.size()), SQLITE_TRANSIENT);
      return *this;
    }
    Statement& real(double v) {
      sqlite3_bind_double(stmt, next++, v);
      return *this;
    }
    Statement& integer(long long v) {
      sqlite3_bind_int64(stmt, next++, v);
      return *this;
    }
    bool step() {
      const int rc = sqlite3_step(stmt);
      if (rc == SQLITE_ROW) return true;
      if (rc == SQLITE_DONE) return false;
      store.fail("step");
    }
    std::string column(int i) const {
      const unsigned char* t = sqlite3_column_text(stmt, i);
      return t ? reinterpret_cast<const char*>(t) : "";
    }
  };

  JobRecord row(const Statement& s) const {
    JobRecord r;
    r.id = s.column(0);
    r.state = parseJobState(s.column(1));
    r.job_json = s.column(2);
    r.stage = s.column(3);
    r.fraction = sqlite3_column_double(s.stmt, 4);
    r.error = s.column(5);
    r.worker = s.column(6);
    r.attempts = sqlite3_column_int(s.stmt, 7);
    r.cancel_requested = sqlite3_column_int(s.stmt, 8) != 0;
    r.submitted_s = sqlite3_column_double(s.stmt, 9);
    r.started_s = sqlite3_column_double(s.stmt, 10);
    r.finished_s = sqlite3_column_double(s.stmt, 11);
    r.timings_json = s.column(12);
    r.owner = s.column(13);
    return r;
  }
};

constexpr const char* kColumns =
    "id, state, job, stage, fraction, error, worker, attempts, cancel_requested, submitted, started, finished, timings, owner";

JobStore::JobStore(const std::filesystem::path& database) : impl_(std::make_unique<Impl>()) {
  auto& m = *impl_;
  m.path = database;
  if (sqlite3_open_v2(database.string().c_str(), &m.db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX, nullptr) !=
      SQLITE_OK) {
    const std::string why = m.db ? sqlite3_errmsg(m.db) : "out of memory";
    sqlite3_close(m.db);
    m.db = nullptr;
    throw Error(database.string() + ": cannot open the job database: " + why);
  }
  sqlite3_busy_timeout(m.db, 10000);  // another process holding the write lock: wait, do not fail
  try {
    m.exec("PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL;");
    m.exec(
        "CREATE TABLE IF NOT EXISTS jobs ("
        " seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT UNIQUE NOT NULL, state TEXT NOT NULL, job TEXT NOT NULL,"
        " stage TEXT NOT NULL DEFAULT '', fraction REAL NOT NULL DEFAULT 0, error TEXT NOT NULL DEFAULT '',"
        " worker TEXT NOT NULL DEFAULT '', attempts INTEGER NOT NULL DEFAULT 0, cancel_requested INTEGER NOT NULL DEFAULT 0,"
        " submitted REAL NOT NULL, started REAL NOT NULL DEFAULT 0, finished REAL NOT NULL DEFAULT 0,"
        " timings TEXT NOT NULL DEFAULT '');"
        "CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs (state, seq);");
    // Databases from before tenants (issue 30) get the owner column; their jobs have none.
    bool has_owner = false;
    {
      Impl::Statement s(m, "SELECT name FROM pragma_table_info('jobs') WHERE name = 'owner'");
      has_owner = s.step();
    }
    if (!has_owner) m.exec("ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT ''");
    // ... and the time before which a job retried after an infrastructure error is not claimed.
    bool has_not_before = false;
    {
      Impl::Statement s(m, "SELECT name FROM pragma_table_info('jobs') WHERE name = 'not_before'");
      has_not_before = s.step();
    }
    if (!has_not_before) m.exec("ALTER TABLE jobs ADD COLUMN not_before REAL NOT NULL DEFAULT 0");
  } catch (...) {
    sqlite3_close(m.db);
    m.db = nullptr;
    throw;
  }
}

JobStore::~JobStore() {
  if (impl_ && impl_->db) sqlite3_close(impl_->db);
}

std::string JobStore::enqueue(const std::string& job_json) {
  for (;;) {
    const std::string id = newJobId();
    if (enqueue(id, job_json, "")) return id;
  }
}

bool JobStore::enqueue(const std::string& id, const std::string& job_json, const std::string& owner) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "INSERT OR IGNORE INTO jobs (id, state, job, submitted, owner) VALUES (?, 'queued', ?, ?, ?)");
  s.text(id).text(job_json).real(now()).text(owner).step();
  return sqlite3_changes(m.db) == 1;
}

std::optional<JobRecord> JobStore::claim(const std::string& worker) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  m.exec("BEGIN IMMEDIATE");
  try {
    std::optional<std::string> id;
    {
      Impl::Statement s(m, "SELECT id FROM jobs WHERE state = 'queued' AND not_before <= ? ORDER BY seq LIMIT 1");
      s.real(now());
      if (s.step()) id = s.column(0);
    }
    std::optional<JobRecord> r;
    if (id) {
      Impl::Statement u(m, "UPDATE jobs SET state = 'running', worker = ?, attempts = attempts + 1, started = ?, stage = '', fraction = 0 WHERE id = ?");
      u.text(worker).real(now()).text(*id).step();
      Impl::Statement s(m, (std::string("SELECT ") + kColumns + " FROM jobs WHERE id = ?").c_str());
      s.text(*id);
      if (s.step()) r = m.row(s);
    }
    m.exec("COMMIT");
    return r;
  } catch (...) {
    sqlite3_exec(m.db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

void JobStore::progress(const std::string& id, const std::string& stage, double fraction) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "UPDATE jobs SET stage = ?, fraction = ? WHERE id = ? AND state = 'running'");
  s.text(stage).real(fraction).text(id).step();
}

bool JobStore::finish(const std::string& id, JobState state, const std::string& error, const std::string& timings_json) {
  if (state == JobState::Queued || state == JobState::Running) throw Error("job store: finish needs done, failed or cancelled");
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "UPDATE jobs SET state = ?, error = ?, finished = ?, timings = ? WHERE id = ? AND state = 'running'");
  s.text(jobStateName(state)).text(error).real(now()).text(timings_json).text(id).step();
  return sqlite3_changes(m.db) == 1;
}

bool JobStore::release(const std::string& id) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "UPDATE jobs SET state = 'queued', worker = '', stage = '', fraction = 0 WHERE id = ? AND state = 'running'");
  s.text(id).step();
  return sqlite3_changes(m.db) == 1;
}

bool JobStore::retry(const std::string& id, const std::string& error, double delay_s) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "UPDATE jobs SET state = 'queued', worker = '', stage = '', fraction = 0, error = ?, not_before = ? WHERE id = ? AND state = 'running'");
  s.text(error).real(now() + delay_s).text(id).step();
  return sqlite3_changes(m.db) == 1;
}

std::vector<std::string> JobStore::finishedTimings() {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  std::vector<std::string> out;
  // The latest 10000, oldest first (a scrape stays cheap on a node that ran many jobs).
  Impl::Statement s(m, "SELECT timings FROM (SELECT seq, timings FROM jobs WHERE state = 'done' AND timings != '' ORDER BY seq DESC LIMIT 10000) ORDER BY seq");
  while (s.step()) out.push_back(s.column(0));
  return out;
}

bool JobStore::cancel(const std::string& id) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  {
    Impl::Statement s(m, "UPDATE jobs SET state = 'cancelled', error = 'cancelled before it started', finished = ? WHERE id = ? AND state = 'queued'");
    s.real(now()).text(id).step();
    if (sqlite3_changes(m.db) == 1) return true;
  }
  Impl::Statement s(m, "UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND state = 'running'");
  s.text(id).step();
  return sqlite3_changes(m.db) == 1;
}

bool JobStore::cancelRequested(const std::string& id) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "SELECT cancel_requested FROM jobs WHERE id = ?");
  s.text(id);
  return s.step() && sqlite3_column_int(s.stmt, 0) != 0;
}

std::size_t JobStore::requeueRunning(int max_attempts) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  {
    Impl::Statement d(m,
                      "UPDATE jobs SET state = 'failed', finished = ?, error = 'dead-lettered: started ' || attempts || "
                      "' times, and each time the server stopped while running it (in stage ' || "
                      "CASE stage WHEN '' THEN 'none' ELSE stage END || '); --max-deliveries ' || ? "
                      "WHERE state = 'running' AND cancel_requested = 0 AND attempts >= ?");
    d.real(now()).integer(max_attempts).integer(max_attempts).step();
  }
  Impl::Statement s(m, "UPDATE jobs SET state = 'queued', worker = '', stage = '', fraction = 0 WHERE state = 'running' AND cancel_requested = 0");
  s.step();
  const std::size_t requeued = std::size_t(sqlite3_changes(m.db));
  // A job whose cancellation was asked for while it ran is not started again.
  Impl::Statement c(m, "UPDATE jobs SET state = 'cancelled', error = 'cancelled while running', finished = ? WHERE state = 'running'");
  c.real(now()).step();
  return requeued;
}

std::optional<JobRecord> JobStore::get(const std::string& id) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, (std::string("SELECT ") + kColumns + " FROM jobs WHERE id = ?").c_str());
  s.text(id);
  if (!s.step()) return std::nullopt;
  return m.row(s);
}

std::map<JobState, std::size_t> JobStore::counts() {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  std::map<JobState, std::size_t> out;
  for (int i = 0; i < 5; ++i) out[JobState(i)] = 0;
  Impl::Statement s(m, "SELECT state, COUNT(*) FROM jobs GROUP BY state");
  while (s.step()) out[parseJobState(s.column(0))] = std::size_t(sqlite3_column_int64(s.stmt, 1));
  return out;
}

std::vector<std::string> JobStore::ids() {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  std::vector<std::string> out;
  Impl::Statement s(m, "SELECT id FROM jobs ORDER BY seq");
  while (s.step()) out.push_back(s.column(0));
  return out;
}

bool JobStore::remove(const std::string& id) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "DELETE FROM jobs WHERE id = ? AND state IN ('done', 'failed', 'cancelled')");
  s.text(id).step();
  return sqlite3_changes(m.db) == 1;
}

std::vector<std::string> JobStore::endedBefore(double unix_s, std::size_t limit) {
  auto& m = *impl_;
  std::lock_guard lock(m.mutex);
  Impl::Statement s(m, "SELECT id FROM jobs WHERE state IN ('done', 'failed', 'cancelled') AND finished < ? ORDER BY finished LIMIT ?");
  s.real(unix_s).integer((long long)limit);
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.column(0));
  return out;
}

}  // namespace castforge::server
