// hasel plot <input>...: figures (PNG + SVG, gnuplot via common/plot) of
//   - an experiment CSV with q_ref_m (a closed-loop run: `hasel experiment`, `hasel rig`,
//     `hasel export`): the paper's layout for what its scenario holds (Fig. 8 ramps, Fig. 9/10
//     sines with amplitude ratio and phase, Fig. 11 load steps); without q_ref_m: the measured
//     stroke, current and voltage;
//   - a recording (.db): exported in memory (as `hasel export`), then as its CSV;
//   - a comparison CSV written beside a figure of `diagnose` / `identify` (first line "# title");
//   - a folder: every CSV in it (a run folder of `hasel rig`, a `hasel experiment` folder, a
//     `hasel diagnose` report folder), the recording when it holds no CSV.
// With sines of two or more frequencies over all inputs, also bode.png/.svg: amplitude ratio and
// phase lag over frequency per controller. Files go beside each input, or into --out-dir.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/plot/comparison.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"
#include "plot_figures.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;

bool is_comparison_csv(const std::string& path) {
  std::ifstream in(path);
  std::string first;
  std::getline(in, first);
  return first.rfind("# ", 0) == 0;
}

// The scenario path a recording's run configuration names (the rig config's "scenario").
std::string scenario_of_recording(const std::string& db) {
  const recording::RecordingReader r(db);
  for (const auto& rc : r.run_configs()) {
    const auto j = nlohmann::json::parse(rc.config_json, nullptr, false);
    if (j.is_object() && j.contains("scenario") && j["scenario"].is_string()) return j["scenario"];
  }
  return "";
}

struct Plotter {
  std::string out_dir, scenario;
  std::vector<SinePoint> sines;
  std::vector<std::string> written;

  std::string base_for(const std::string& input) const {
    const fs::path p(input);
    const fs::path dir = out_dir.empty() ? p.parent_path() : fs::path(out_dir);
    return (dir / p.stem()).string();
  }

  void experiment(io::Experiment e, const std::string& base) {
    if (!e.has("q_ref_m")) {
      done(plot::render(experiment_figure(e), base));
      return;
    }
    const CsvMetrics m = csv_metrics(e, scenario);
    if (!m.note.empty()) std::printf("plot: %s: %s\n", e.source.c_str(), m.note.c_str());
    done(plot::render(tracking_figure(e, m), base));
    std::string ctl = e.meta.value("controller", std::string());
    if (ctl.empty() && e.meta.contains("controller_file") && e.meta["controller_file"].is_string())
      ctl = fs::path(e.meta["controller_file"].get<std::string>()).stem().string();
    for (const auto& s : m.metrics.sines)
      sines.push_back({ctl, s.frequency_Hz, s.amplitude_ratio, s.phase_lag_deg});
  }

  void done(const plot::Rendered& r) {
    std::printf("plot: wrote %s, %s\n", r.png.c_str(), r.svg.c_str());
    std::fflush(stdout);
    written.push_back(r.png);
  }

  void file(const std::string& path) {
    const std::string ext = fs::path(path).extension().string();
    if (ext == ".db") {
      const auto r = recording::export_experiment(path);
      io::Experiment e = r.experiment;
      e.source = path;
      if (!e.meta.contains("scenario")) {
        const std::string s = scenario_of_recording(path);
        if (!s.empty()) e.meta["scenario"] = s;
      }
      experiment(std::move(e), base_for(path));
    } else if (ext == ".csv") {
      if (is_comparison_csv(path)) {
        done(
            plot::render(plot::comparison_figure(plot::read_comparison_csv(path)), base_for(path)));
      } else {
        experiment(io::read_experiment(path), base_for(path));
      }
    } else {
      throw std::runtime_error(path + ": not a recording (.db), a CSV or a folder");
    }
  }

  void folder(const std::string& dir) {
    std::set<std::string> csvs, dbs;
    for (const auto& de : fs::directory_iterator(dir)) {
      if (!de.is_regular_file()) continue;
      const std::string p = de.path().string();
      if (de.path().extension() == ".csv") csvs.insert(p);
      if (de.path().extension() == ".db") dbs.insert(p);
    }
    if (csvs.empty() && dbs.empty())
      throw std::runtime_error(dir + ": no CSV and no recording (.db) in this folder");
    for (const auto& c : csvs) file(c);
    if (csvs.empty())
      for (const auto& d : dbs) file(d);
  }

  void bode(const std::string& dir) {
    std::set<double> freqs;
    for (const auto& s : sines) freqs.insert(std::round(s.frequency_Hz * 1e6));
    if (freqs.size() < 2) return;
    done(plot::render(bode_figure(sines), (fs::path(dir) / "bode").string()));
  }
};

}  // namespace

std::vector<std::string> plot_inputs(const std::vector<std::string>& inputs,
                                     const std::string& out_dir, const std::string& scenario) {
  Plotter p{out_dir, scenario, {}, {}};
  if (!out_dir.empty()) fs::create_directories(out_dir);
  for (const auto& in : inputs) {
    if (!fs::exists(in)) throw std::runtime_error(in + ": no such file or folder");
    if (fs::is_directory(in))
      p.folder(in);
    else
      p.file(in);
  }
  const std::string first = inputs.empty() ? "." : inputs.front();
  p.bode(!out_dir.empty()
             ? out_dir
             : (fs::is_directory(first) ? first : fs::path(first).parent_path().string()));
  return p.written;
}

void register_plot(CLI::App& app) {
  struct Args {
    std::vector<std::string> inputs;
    std::string out_dir, scenario;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand(
      "plot",
      "figures (PNG + SVG) of recordings, experiment CSVs, run folders and diagnose reports");
  sub->add_option("input", a->inputs, "recording (.db), CSV or folder (repeatable)")->required();
  sub->add_option("--out-dir,-o", a->out_dir,
                  "folder for the figures (default: beside each input)");
  sub->add_option("--scenario,-s", a->scenario,
                  "scenario file for the reference segments (default: the CSV's sidecar)")
      ->check(CLI::ExistingFile);
  sub->callback([a] { plot_inputs(a->inputs, a->out_dir, a->scenario); });
}

}  // namespace hasel::cli
