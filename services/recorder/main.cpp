// recorder: subscribes to every rig topic and writes a self-describing SQLite recording.
// See README.md in this folder.
#include <signal.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <iostream>

#include "hasel/recording/schema.hpp"
#include "hasel/service/option_checks.hpp"
#include "recorder_dds.hpp"
#include "recorder_node.hpp"

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }  // lock-free atomic: signal safe
}  // namespace

int main(int argc, char** argv) {
  using namespace hasel::recorder;
  CLI::App app{"recorder: records every HASEL rig topic into a SQLite recording (see README.md)"};
  std::string config_file, output, tag, service_name;
  std::vector<std::string> partitions, run_configs;
  uint32_t domain = 0;
  int batch_ms = 0, status_ms = -1;
  double duration_s = -1;
  bool overwrite = false, continue_run = false;
  app.add_option("--config", config_file, "JSON config file (keys as in README.md)");
  app.add_option("-o,--output", output, "recording file (default recording.db)");
  app.add_option("--domain", domain, "DDS domain id (default 0)")->check(CLI::Range(0, 232));
  app.add_option("--tag", tag, "Discovery/Tag: only peers with the same tag are seen");
  app.add_option("--partition", partitions,
                 "partition(s) of the device/simulation topics (default: sim); repeatable");
  app.add_option("--run-config", run_configs, "store this config file in run_configs; repeatable");
  app.add_option("--service-name", service_name, "Heartbeat key (default recorder)");
  app.add_option("--batch-ms", batch_ms, "write a transaction at least this often (default 50)")
      ->check(CLI::Range(1, 60000));
  app.add_option("--status-ms", status_ms, "status line period, 0 = none (default 1000)")
      ->check(CLI::Range(0, 3600000));
  app.add_option("--duration", duration_s,
                 "stop after this many seconds (default: at SIGINT/SIGTERM)")
      ->check(hasel::cli::checks::kPositive);
  app.add_flag("--overwrite", overwrite, "replace an existing recording file");
  app.add_flag("--continue", continue_run,
               "the output exists (its recorder died): continue the run in the next segment "
               "beside it, <stem>.seg<k>.db (docs/file-formats.md, \"Segments\")");
  CLI11_PARSE(app, argc, argv);

  try {
    RecorderConfig cfg;
    if (!config_file.empty()) cfg = load_config_file(config_file);
    if (app.count("--output")) cfg.output = output;
    if (app.count("--domain")) cfg.domain = domain;
    if (app.count("--tag")) cfg.tag = tag;
    if (app.count("--partition")) cfg.partitions = partitions;
    if (app.count("--service-name")) cfg.service_name = service_name;
    if (app.count("--batch-ms")) cfg.batch_ms = batch_ms;
    if (app.count("--status-ms")) cfg.status_ms = status_ms;
    if (app.count("--duration")) cfg.duration_s = duration_s;
    if (overwrite) cfg.overwrite = true;
    if (continue_run) cfg.continue_run = true;
    for (const auto& f : run_configs) cfg.run_config_files.push_back(f);
    validate(cfg, "command line");
    if (cfg.batch_ms < 1) throw ConfigError("command line: --batch-ms must be >= 1");

    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    return run_recorder(cfg, g_stop, std::cout);
  } catch (const ConfigError& e) {
    std::cerr << "recorder: config error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "recorder: error: " << e.what() << "\n";
    return 1;
  }
}
