// Bad inputs and faults, on the real binary (docs/reliability.md): nothing hangs, nothing is half
// written, every refusal names its field and exits 2, and the same job gives the same bytes.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <thread>

#include "support/test_support.h"

using castforge::test::readFile;
using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;

namespace {

std::string exe() { return CASTFORGE_EXE; }

/// A small design: one FEA run (sigma-bar high enough that the risky set is empty), ~12 s here.
const std::string kSmallDesign = " design --sample forearm --triangles 12000 --cells 120 --fea-voxel 2 --sigma-bar 40";

double secondsOf(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Every regular file under `dir` (relative path -> bytes).
std::map<std::string, std::string> contents(const fs::path& dir) {
  std::map<std::string, std::string> files;
  if (!fs::is_directory(dir)) return files;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = readFile(e.path());
  return files;
}

/// Names in `parent` that a run leaves behind when it is not clean: staging folders, temporaries.
std::vector<std::string> leftovers(const fs::path& parent) {
  std::vector<std::string> names;
  for (const auto& e : fs::recursive_directory_iterator(parent)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp-") != std::string::npos) names.push_back(fs::relative(e.path(), parent).string());
  }
  return names;
}

/// A design folder is complete when metrics.json lists outputs that all exist.
bool completeDesign(const fs::path& dir) {
  if (!fs::is_regular_file(dir / "metrics.json")) return false;
  const auto m = nlohmann::json::parse(readFile(dir / "metrics.json"), nullptr, false);
  if (m.is_discarded() || !m.contains("outputs")) return false;
  for (const auto& f : m["outputs"])
    if (!fs::is_regular_file(fs::path(f.get<std::string>()))) return false;
  return true;
}

/// Starts `command` (argv through /bin/sh) in its own process; returns the pid.
pid_t spawn(const std::string& command) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl("/bin/sh", "sh", "-c", ("exec " + command + " >/dev/null 2>&1").c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}
int waitExit(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

/// The folder a complete small design was written to, made once per test process.
const fs::path& previousDesign() {
  static const fs::path dir = [] {
    const fs::path d = scratchDir("cli_faults_previous_" + std::to_string(::getpid())) / "cast";
    const auto r = runCommand(exe() + kSmallDesign + " -o " + d.string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return d;
  }();
  return dir;
}

/// A forearm of `triangles` with castforge thermal's C and rho, as a user makes it: sample --thermal,
/// then thermal. Returns the thermal.ply (ASSERTs inside: call through ASSERT_NO_FATAL_FAILURE).
void makeThermalPly(const fs::path& dir, int triangles, fs::path& ply) {
  auto r = runCommand(exe() + " sample forearm --triangles " + std::to_string(triangles) + " -o " + (dir / "arm.ply").string() +
                      " --thermal " + (dir / "cap").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = runCommand(exe() + " thermal " + (dir / "cap/forearm.ply").string() + " --body-part forearm --no-previews -o " +
                 (dir / "th").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ply = dir / "th/thermal.ply";
}

TEST(Faults, a_band_wider_than_the_cells_is_refused_at_once) {
  const fs::path dir = scratchDir("cli_faults_r");
  fs::path ply;
  ASSERT_NO_FATAL_FAILURE(makeThermalPly(dir, 6000, ply));
  castforge::test::CommandResult r;
  const double s = secondsOf([&] {
    r = runCommand(exe() + " pattern " + ply.string() + " --cells 100 --r 1e6 --out " +
                   (dir / "p").string() + " 2>&1");
  });
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("is too large for 100 cells"), std::string::npos) << r.output;
  EXPECT_LT(s, 2.0);
  EXPECT_FALSE(fs::exists(dir / "p"));
}

TEST(Faults, a_scan_in_metres_and_a_micrometre_voxel_are_refused_at_once) {
  const fs::path dir = scratchDir("cli_faults_units");
  auto r = runCommand(exe() + " sample forearm --triangles 4000 -o " + (dir / "arm.obj").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The same forearm 40 times larger: 10 m long (a unit mistake).
  castforge::test::writeScaledObj(dir / "arm.obj", dir / "big.obj", 40);

  double s = secondsOf([&] {
    r = runCommand(exe() + " design --mesh " + (dir / "big.obj").string() + " --body-part forearm --thermal synthetic -o " +
                   (dir / "big").string() + " 2>&1");
  });
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("a limb is 50 to 1500 mm long"), std::string::npos) << r.output;
  EXPECT_LT(s, 2.0);

  std::ofstream(dir / "job.json") << R"({"input": {"sample": "forearm"}, "fea": {"voxel_size_mm": 1e-6}, "output": ")"
                                  << (dir / "o").string() << R"("})";
  s = secondsOf([&] { r = runCommand(exe() + " design " + (dir / "job.json").string() + " 2>&1"); });
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("fea.voxel_size_mm = 1e-06 must be in [0.1, 5]"), std::string::npos) << r.output;
  EXPECT_LT(s, 2.0);
  r = runCommand(exe() + " design --sample forearm --solid-voxel 1e-6 -o " + (dir / "o2").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("solid.voxel_size_mm = 1e-06 must be in [0.1, 5]"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("ArithmeticError"), std::string::npos) << r.output;
}

TEST(Faults, a_job_larger_than_this_machine_is_refused_before_the_work) {
  // A 0.1 mm solid on the forearm sample needs ~42 GB (design::estimateResources): refused on a
  // machine with less than ~47 GB; elsewhere the job would run, so the test is skipped.
  const double memory_gb = double(::sysconf(_SC_PHYS_PAGES)) * double(::sysconf(_SC_PAGE_SIZE)) / 1e9;
  if (memory_gb > 40) GTEST_SKIP() << "this machine has " << memory_gb << " GB: the job would fit";
  const fs::path dir = scratchDir("cli_faults_memory");
  castforge::test::CommandResult r;
  const double s = secondsOf([&] {
    r = runCommand(exe() + " design --sample forearm --solid-voxel 0.1 -o " + (dir / "o").string() + " 2>&1");
  });
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("this job needs about"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("solid.voxel_size_mm = 0.1"), std::string::npos) << r.output;
  EXPECT_LT(s, 5.0);  // the sample and its region first (~1 s), then the refusal
  EXPECT_FALSE(fs::exists(dir / "o"));
}

TEST(Faults, contradictions_negative_counts_and_folders_are_refused_with_exit_2) {
  const fs::path dir = scratchDir("cli_faults_refusals");
  struct Case {
    std::string args, expect;
  };
  std::ofstream(dir / "margin.json") << R"({"input": {"sample": "forearm", "region_margin_fraction": 0.6}, "output": "o"})";
  const Case cases[] = {
      {" design --sample forearm --cells -5 -o " + (dir / "o").string(), "--cells: must not be negative (got -5)"},
      {" sample forearm --seed -1 -o " + (dir / "s.ply").string(), "--seed: must not be negative (got -1)"},
      {" design " + dir.string(), "is a folder, not a job file"},
      {" design " + (dir / "margin.json").string(), "input.region_margin_fraction = 0.6 applies to input.mesh only"},
      {" design --mesh x.stl --body-part forearm --capture c.json --thermal synthetic -o " + (dir / "o").string(),
       "contradicts --thermal synthetic"},
      {" design --mesh x.stl --body-part forearm -o " + (dir / "o").string(),
       "input.mesh needs thermal input: input.capture (--capture capture.json: the patient's thermal images) or "
       "input.thermal = synthetic (--thermal synthetic"},
  };
  for (const Case& c : cases) {
    const auto r = runCommand(exe() + c.args + " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
  }
  // Meshes and planes: the message names what is actually wrong.
  std::ofstream(dir / "zero.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n";
  std::ofstream(dir / "huge.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 123456789012345678901\n";
  std::ofstream(dir / "noext") << "v 0 0 0\n";
  std::ofstream(dir / "tri.obj") << "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2 3\n";
  fs::create_directories(dir / "folder.stl");
  const Case meshes[] = {
      {" info " + (dir / "zero.obj").string(), "line 4: vertex index 0 (OBJ indices start at 1"},
      {" info " + (dir / "huge.obj").string(), "vertex index '123456789012345678901' is far beyond any vertex count"},
      {" info " + (dir / "noext").string(), "the file name has no extension"},
      {" info " + (dir / "folder.stl").string(), "is a folder, not a mesh file"},
      {" trim " + (dir / "tri.obj").string() + " --plane nan,0,20,0,0,1 -o " + (dir / "t.ply").string(),
       "the point (px, py, pz) must be finite"},
      {" devices", "CASTFORGE_DEVICE=99: no device with that index"},
  };
  for (const Case& c : meshes) {
    const std::string env = c.args == " devices" ? "CASTFORGE_DEVICE=99 " : "";
    const auto r = runCommand(env + exe() + c.args + " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
  }
  // An output that cannot be written is refused before the work, not after it.
  const double s = secondsOf([&] {
    const auto r = runCommand(exe() + kSmallDesign + " -o /proc/castforge-out 2>&1");
    EXPECT_EQ(r.exit_code, 2) << r.output;
    EXPECT_NE(r.output.find("/proc/castforge-out: cannot create"), std::string::npos) << r.output;
  });
  EXPECT_LT(s, 2.0);
  // A folder of the user's own is never taken for an output (the output replaces its folder).
  fs::create_directories(dir / "mine");
  std::ofstream(dir / "mine" / "notes.txt") << "keep me";
  const auto r = runCommand(exe() + kSmallDesign + " -o " + (dir / "mine").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("holds files castforge did not write"), std::string::npos) << r.output;
  EXPECT_EQ(readFile(dir / "mine" / "notes.txt"), "keep me");
}

TEST(Faults, the_same_job_gives_byte_identical_3mf_and_vdb) {
  const fs::path& first = previousDesign();
  const fs::path again = scratchDir("cli_faults_again") / "cast";
  const auto r = runCommand(exe() + kSmallDesign + " -o " + again.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"cast.3mf", "stress.vdb", "half_a.stl", "half_b.stl", "solid.ply"})
    EXPECT_TRUE(readFile(first / f) == readFile(again / f)) << f << " differs between two runs of one job";
}

/// Waits until the run writing `target` has begun its write stage: its staging folder
/// (<parent>/.<name>.tmp-<pid>-<n>) holds a file. False when the process ended first or after 60 s.
bool waitForWriteStage(const fs::path& target, pid_t pid) {
  std::string prefix(1, '.');  // appended step by step: GCC 12 warns falsely on "." + string
  prefix += target.filename().string();
  prefix += ".tmp-" + std::to_string(pid) + "-";
  for (int i = 0; i < 60000; ++i) {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(target.parent_path(), ec))
      if (e.path().filename().string().rfind(prefix, 0) == 0 && !fs::is_empty(e.path(), ec)) return true;
    if (::waitpid(pid, nullptr, WNOHANG) == pid) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return false;
}

/// SIGINT `trials` times into re-runs of `command` writing `out`, each at a random moment of its
/// write stage (after its first file is in the staging folder): the folder is always the previous
/// complete one or, when the run got to commit, the new complete one (the same job: the same bytes but
/// for metrics.json's times), and no temporary is left.
void interruptWriteStages(const std::string& command, const fs::path& out, int trials, double max_delay_s) {
  auto current = contents(out);
  ASSERT_FALSE(current.empty());
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> delay(0.0, max_delay_s);
  int interrupted = 0;
  for (int trial = 0; trial < trials; ++trial) {
    const pid_t pid = spawn(command);
    if (waitForWriteStage(out, pid)) {
      std::this_thread::sleep_for(std::chrono::duration<double>(delay(rng)));
      ::kill(pid, SIGINT);
    }
    const int code = waitExit(pid);
    EXPECT_TRUE(code == 0 || code == 130) << "trial " << trial << ": exit " << code;
    const auto now = contents(out);
    if (code == 130) {
      ++interrupted;
      EXPECT_TRUE(now == current) << "trial " << trial << ": interrupted, but the folder changed";
    } else {
      // Committed: the new complete folder (the same job: the same bytes but for metrics.json's times).
      ASSERT_EQ(now.size(), current.size()) << "trial " << trial;
      for (const auto& [name, bytes] : current) {
        if (name == "metrics.json") continue;
        EXPECT_TRUE(now.at(name) == bytes) << "trial " << trial << ": " << name;
      }
      current = now;
    }
    EXPECT_TRUE(leftovers(out.parent_path()).empty()) << "trial " << trial << ": " << leftovers(out.parent_path()).front();
  }
  EXPECT_GT(interrupted, 0) << "no trial was interrupted before its commit";
}

TEST(Faults, an_interrupted_rerun_leaves_the_previous_folder_or_the_new_one_and_no_temporaries) {
  const fs::path parent = scratchDir("cli_faults_sigint");
  const fs::path out = parent / "cast";
  const auto first = runCommand(exe() + kSmallDesign + " -o " + out.string() + " 2>&1");
  ASSERT_EQ(first.exit_code, 0) << first.output;
  // Early: during the computation, the previous folder stays byte for byte.
  const auto before = contents(out);
  const pid_t pid = spawn(exe() + kSmallDesign + " -o " + out.string());
  std::this_thread::sleep_for(std::chrono::seconds(1));
  ::kill(pid, SIGINT);
  EXPECT_EQ(waitExit(pid), 130);
  EXPECT_TRUE(contents(out) == before);
  EXPECT_TRUE(leftovers(parent).empty());
  // In the write stage (about 1.4 s of this job's 12 s).
  interruptWriteStages(exe() + kSmallDesign + " -o " + out.string(), out, 3, 1.2);
}

TEST(Faults, an_interrupted_pattern_write_leaves_no_partial_folder_20_times) {
  const fs::path parent = scratchDir("cli_faults_pattern_sigint");
  fs::path ply;
  ASSERT_NO_FATAL_FAILURE(makeThermalPly(parent, 8000, ply));
  const std::string command =
      exe() + " pattern " + ply.string() + " --cells 150 --max-iterations 15 --out " + (parent / "p").string();
  const auto r = runCommand(command + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The pattern folder's write stage takes a few tens of ms here.
  interruptWriteStages(command, parent / "p", 20, 0.03);
}

TEST(Faults, a_killed_runs_staging_folder_is_removed_by_the_next_run) {
  const fs::path parent = scratchDir("cli_faults_stale");
  fs::create_directories(parent / ".arm_cap.tmp-999999999-0" / "capture");
  std::ofstream(parent / ".arm_cap.tmp-999999999-0" / "capture" / "T_0.png.tmp-999999999") << "partial";
  std::ofstream(parent / "arm.ply.tmp-999999999") << "partial";  // a killed run's single-file temporary
  const auto r = runCommand(exe() + " sample forearm --triangles 4000 -o " + (parent / "arm.ply").string() + " --views 1 --thermal " +
                            (parent / "arm_cap").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::is_regular_file(parent / "arm_cap" / "capture" / "capture.json"));
  EXPECT_TRUE(leftovers(parent).empty()) << leftovers(parent).front();
}

TEST(Faults, two_runs_into_one_folder_give_one_complete_folder_and_one_clear_refusal) {
  const fs::path parent = scratchDir("cli_faults_concurrent");
  const fs::path out = parent / "cast";
  const pid_t first = spawn(exe() + kSmallDesign + " -o " + out.string());
  // Wait until the first run holds the folder (its lock file names it).
  for (int i = 0; i < 100 && readFile(parent / ".cast.lock").find(std::to_string(first)) == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const auto second = runCommand(exe() + kSmallDesign + " -o " + out.string() + " 2>&1");
  EXPECT_EQ(second.exit_code, 2) << second.output;
  EXPECT_NE(second.output.find("another castforge run is writing this folder (pid " + std::to_string(first) + ")"),
            std::string::npos)
      << second.output;
  EXPECT_EQ(waitExit(first), 0);
  EXPECT_TRUE(completeDesign(out));
  EXPECT_TRUE(leftovers(parent).empty());
}

/// A small tmpfs at `dir` (root only); false when it cannot be mounted here.
bool mountSmallDisk(const fs::path& dir, const char* size) {
  fs::create_directories(dir);
  return ::mount("tmpfs", dir.c_str(), "tmpfs", 0, (std::string("size=") + size).c_str()) == 0;
}

TEST(Faults, a_full_disk_leaves_no_partial_output) {
  const fs::path parent = scratchDir("cli_faults_full_disk");
  const fs::path disk = parent / "disk";
  if (!mountSmallDisk(disk, "256k"))
    GTEST_SKIP() << "cannot mount a 256 KiB tmpfs at " << disk << " (needs root and CAP_SYS_ADMIN): " << std::strerror(errno);
  struct Unmount {
    fs::path p;
    ~Unmount() { ::umount2(p.c_str(), MNT_DETACH); }
  } unmount{disk};
  // sample --thermal: the capture (8 PNGs of 640x480) does not fit.
  auto r = runCommand(exe() + " sample forearm --triangles 4000 -o " + (parent / "arm.ply").string() + " --thermal " +
                      (disk / "cap").string() + " 2>&1");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(disk / "cap")) << r.output;
  EXPECT_TRUE(leftovers(disk).empty()) << leftovers(disk).front();
  // thermal with its previews.
  r = runCommand(exe() + " sample forearm --triangles 4000 -o " + (parent / "arm2.ply").string() + " --views 1 --thermal " +
                 (parent / "cap").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = runCommand(exe() + " thermal " + (parent / "cap/forearm.ply").string() + " --body-part forearm -o " + (disk / "th").string() +
                 " 2>&1");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(disk / "th")) << r.output;
  EXPECT_TRUE(leftovers(disk).empty()) << leftovers(disk).front();
  // design.
  r = runCommand(exe() + kSmallDesign + " -o " + (disk / "cast").string() + " 2>&1");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(disk / "cast")) << r.output;
  EXPECT_TRUE(leftovers(disk).empty()) << leftovers(disk).front();
}

}  // namespace
