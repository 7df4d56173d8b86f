#pragma once
// @brief All-or-nothing output folders, and the interruption flag that cancels a run cleanly.
//
//   OutputFolder out("out/cast");            // locks out/cast, removes dead runs' leftovers, creates
//                                            // the staging folder out/.cast.tmp-<pid>-<n>
//   writeEverything(out.staging());          // ... the run writes only there
//   out.commit();                            // one rename puts it in place (the old folder goes only now)
//   // no commit (an exception, Ctrl-C): the staging folder is removed, out/cast stays as it was
//
// Guarantees (docs/reliability.md):
//   - the target is either the previous complete folder or the new complete one, never a mix: commit
//     swaps the two with renameat2(RENAME_EXCHANGE) (a plain rename when there is no previous one);
//   - an existing target is replaced only when it is empty or holds a file a castforge run writes
//     (metrics.json; capture/capture.json for a capture folder): never a folder of the user's own;
//   - a second run into the same target, while one holds it, is refused at once (flock on
//     "<parent>/.<name>.lock"): InputError naming the other run's pid;
//   - staging folders of runs that were killed (their pid is gone) are removed by the next run;
//   - SIGINT / SIGTERM (installInterruptHandlers) set a flag the progress callbacks and commit() read:
//     the run stops with Cancelled and leaves the previous folder.

#include <filesystem>
#include <string>
#include <vector>

namespace castforge {

/// Installs SIGINT and SIGTERM handlers that set the interruption flag (once per process).
void installInterruptHandlers();
/// True once SIGINT or SIGTERM arrived (or requestInterrupt was called).
bool interruptRequested();
/// Sets the flag (tests; a server's cancel).
void requestInterrupt();
/// Throws Cancelled("interrupted") when the flag is set.
void throwIfInterrupted();

class OutputFolder {
 public:
  /// Locks `target` and creates its staging folder. InputError when the target is a file, its parent
  /// cannot be created or written, or another run holds the lock, and when the target exists, is not
  /// empty and holds none of `markers` (files a castforge run writes there): commit replaces the
  /// whole folder, so a folder of the user's own is never taken for an output.
  explicit OutputFolder(std::filesystem::path target, std::vector<std::string> markers = {"metrics.json"});
  /// Removes the staging folder unless committed, and releases the lock.
  ~OutputFolder();
  OutputFolder(const OutputFolder&) = delete;
  OutputFolder& operator=(const OutputFolder&) = delete;

  const std::filesystem::path& target() const { return target_; }
  /// Where the run writes (empty, created by the constructor).
  const std::filesystem::path& staging() const { return staging_; }
  /// Puts the staging folder in place of the target in one step; throws Cancelled when an interrupt
  /// arrived before it (the previous folder stays). After it, staging() is gone.
  void commit();

 private:
  std::filesystem::path target_, staging_, lock_path_;
  int lock_fd_ = -1;
  bool committed_ = false;
};

}  // namespace castforge
