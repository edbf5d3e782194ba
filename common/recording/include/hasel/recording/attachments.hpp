// Files stored inside a recording (table `files`): the run configuration and every file it
// names (scenario, controller, model; the scenario's plant model), the deployment, so a
// recording says exactly what ran even after the files changed. The role comes from the
// file's "schema" key (hasel-services/1 -> run_config, hasel-scenario/1 -> scenario,
// hasel-controller/1 -> controller, hasel-model/1 -> model, hasel-deployment/1 ->
// deployment), else "file".
#pragma once

#include <string>
#include <vector>

namespace hasel::recording {

struct AttachedFile {
  std::string role;
  std::string path;     // absolute, as read
  std::string content;  // the bytes of the file
};

// Reads one file; throws RecordingError naming it when it cannot be read.
AttachedFile read_attachment(const std::string& path);

// The file and, when it is JSON, the files it names under "scenario", "controller_file",
// "model", "model_file" (top level, one level down, and a scenario's plant.model_file),
// relative to its folder, recursively, each once. A named file that does not exist throws
// RecordingError naming the file and the key.
std::vector<AttachedFile> attachments_of(const std::string& path);

}  // namespace hasel::recording
