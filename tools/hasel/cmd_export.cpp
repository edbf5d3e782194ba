// hasel export <recording.db> -o out.csv [--actuator N] [--dac-gain G] [--partition P]
// [--shadow S]: converts a recorder recording (services/recorder) to the experiment CSV,
// aligned on the Measurement stream; --shadow adds the shadow twin's columns side by side.
// --format mcap [--compression zstd|lz4|none]: every recorded topic into an MCAP file instead
// (observe/mcap.hpp), for Foxglove Studio, PlotJuggler and the mcap tools.
#include <cstdio>
#include <memory>
#include <string>

#include "commands.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/observe/mcap.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/service/option_checks.hpp"

namespace hasel::cli {

void register_export(CLI::App& app) {
  struct Args {
    std::string recording, out;
    int64_t actuator = -1;
    double dac_gain = 0;
    std::string partition, shadow;
    std::string format = "csv", compression = "zstd";
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "export", "convert a recording (recorder service) to an experiment CSV + .meta.json");
  sub->add_option("recording", args->recording, "recording file (.db)")->required();
  sub->add_option("-o,--output", args->out, "experiment CSV to write")->required();
  sub->add_option("--actuator", args->actuator,
                  "actuator id (required if the recording holds several)")
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--dac-gain", args->dac_gain,
                  "amplifier gain [V/V] for v_V = DacCommand x gain when there is no SimTruth "
                  "(default: from the run configs)")
      ->check(checks::kPositive);
  sub->add_option("--partition", args->partition,
                  "the rig's device/simulation partition (default: the only one besides --shadow)");
  sub->add_option("--shadow", args->shadow,
                  "partition of a shadow twin (plant_simulator device \"shadow\"): adds q_sim_m, "
                  "i_sim_A, v_sim_V, Q_sim_C beside the measured q_m, i_A");
  sub->add_option("--format", args->format, "csv (experiment CSV) or mcap (every topic)")
      ->capture_default_str()
      ->check(CLI::IsMember({"csv", "mcap"}));
  sub->add_option("--compression", args->compression, "MCAP chunk compression: zstd, lz4, none")
      ->capture_default_str()
      ->check(CLI::IsMember({"zstd", "lz4", "none"}));
  sub->callback([args] {
    if (args->format == "mcap") {
      const auto r = observe::export_mcap(args->recording, args->out,
                                          observe::mcap_compression_from_name(args->compression));
      std::printf("%s: %zu messages on %zu channels in %zu %s chunks\n", args->out.c_str(),
                  r.messages, r.channels, r.chunks, args->compression.c_str());
      return;
    }
    recording::ExportOptions o;
    if (!args->partition.empty()) o.partition = args->partition;
    if (!args->shadow.empty()) o.shadow = args->shadow;
    if (args->actuator >= 0) o.actuator = static_cast<uint32_t>(args->actuator);
    if (args->dac_gain > 0) o.dac_gain = args->dac_gain;
    const recording::ExportResult r = recording::export_experiment(args->recording, o);
    for (const std::string& w : r.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
    io::write_experiment(r.experiment, args->out);
    std::printf("%s: %zu rows of actuator %u (v_V from %s", args->out.c_str(), r.experiment.rows(),
                r.actuator, r.v_source.c_str());
    if (r.dropped_leading)
      std::printf("; %zu leading rows before the first voltage skipped", r.dropped_leading);
    if (!args->shadow.empty()) std::printf("; shadow twin from partition %s", args->shadow.c_str());
    std::printf(")\n");
  });
}

}  // namespace hasel::cli
