// The experiment CSV: the one format every tool reads and writes.
//
//   header row, then one row per sample; columns t_s,v_V,q_m,i_A come first when written, then
//   optional columns (p_kgmps, Q_C, H_J, q_ref_m, v_cmd_V, ...). Reading finds columns by name
//   (order free), requires t_s, v_V, q_m and i_A, and fails with file and line on bad input.
//   Sidecar <file>.meta.json: {"load_mass_kg":..., "model_file":..., "description":...,...}.
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace hasel::io {

class CsvError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Experiment {
  std::vector<std::string> columns;         ///< names in file order
  std::vector<std::vector<double>> values;  ///< values[c][row]
  nlohmann::json meta = nlohmann::json::object();
  std::string source;

  std::size_t rows() const { return values.empty() ? 0 : values.front().size(); }
  bool has(const std::string& name) const;
  /// Column by name; throws CsvError naming the file if absent.
  const std::vector<double>& column(const std::string& name) const;
  std::vector<double>& column(const std::string& name);
  /// Adds (or replaces) a column; its length must match.
  void set_column(const std::string& name, std::vector<double> v);
};

/// The required leading columns.
inline const std::vector<std::string>& required_columns() {
  static const std::vector<std::string> k{"t_s", "v_V", "q_m", "i_A"};
  return k;
}

/// Reads a CSV (and its sidecar if present). Non-numeric cells, wrong cell counts and missing
/// required columns fail with "<file>:<line>: ...". Non-finite numbers ("nan", "inf") are read
/// as such: whether they are acceptable is the consumer's decision (identification masks or
/// rejects them with its own message).
Experiment read_experiment(const std::string& path);
/// The same reader with another set of required columns (e.g. {"t_s", "v_V"} for an input).
Experiment read_csv(const std::string& path, const std::vector<std::string>& required);
/// Writes the CSV with the required columns first and the sidecar beside it.
void write_experiment(const Experiment& e, const std::string& path);

std::string meta_path_for(const std::string& csv_path);

}  // namespace hasel::io
