// Run folders that are never reused: <parent>/<name>-YYYYMMDD-HHMMSS (local time; -2, -3, ...
// appended when two runs start in the same second), and <parent>/latest, a relative symbolic
// link to the newest one (replaced atomically).
#pragma once

#include <string>

namespace hasel::cli {

// Creates the folder (and parent) and points <parent>/latest at it; returns its absolute path.
// Throws std::runtime_error naming the folder on failure.
std::string new_run_dir(const std::string& parent, const std::string& name);

// Removes a temporary IIO tree (only paths under /dev/shm/hasel-iio-); true if one was removed.
bool remove_iio_tree(const std::string& root);

}  // namespace hasel::cli
