// The snapshot directory: one HDF5 file per event, named by its id, kept within a bound on the
// number of files and on their total size (the oldest removed first; the newest is always kept).
// A file appears under its name only once it is complete (written as a hidden part, then
// renamed), so a reader never sees half a file. Non-RT; one thread.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace gl::snapshot {

struct StoreOptions {
  std::string dir;
  int max_files = 100;                    // [1, 100000]
  std::int64_t max_bytes = 1024LL << 20;  // [1 MiB, 1 TiB]
  // Remove part files left by a writer that stopped mid-file when the store opens (false when
  // several stores write one directory at once: a study's trials).
  bool remove_parts = true;
};

struct Entry {
  std::string id;
  std::string path;
  std::int64_t bytes = 0;
};

class Store {
 public:
  // Creates the directory (and its parents) if missing and removes part files left by a run
  // that stopped while writing. Throws std::runtime_error naming the directory and the cause
  // when it cannot be created or is not a directory.
  explicit Store(StoreOptions options);

  // Where the file for `id` is written before commit().
  std::string part_path(std::string_view id) const;
  // Moves the finished file into place, then removes the oldest files beyond the bounds.
  // Returns the ids removed. Throws std::runtime_error when the rename fails.
  std::vector<std::string> commit(std::string_view id);
  // Removes a part file that will not be committed (a failed write). Never throws.
  void discard(std::string_view id) noexcept;

  // The files, oldest first (ids sort by time). Files that are not snapshots are ignored.
  std::vector<Entry> list() const;
  // The path of snapshot `id`, or empty when there is none (or `id` is not a valid id).
  std::string find(std::string_view id) const;

  // Ids are file names without ".h5": letters, digits, '.', '_', '-', 1 to 96 characters, not
  // starting with '.'.
  static bool valid_id(std::string_view id) noexcept;

 private:
  StoreOptions options_;
};

}  // namespace gl::snapshot
