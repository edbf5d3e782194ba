#include "hasel/io/experiment_csv.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace hasel::io {

bool Experiment::has(const std::string& name) const {
  return std::find(columns.begin(), columns.end(), name) != columns.end();
}

const std::vector<double>& Experiment::column(const std::string& name) const {
  const auto it = std::find(columns.begin(), columns.end(), name);
  if (it == columns.end()) throw CsvError(source + ": no column '" + name + "'");
  return values[static_cast<std::size_t>(it - columns.begin())];
}

std::vector<double>& Experiment::column(const std::string& name) {
  return const_cast<std::vector<double>&>(static_cast<const Experiment&>(*this).column(name));
}

void Experiment::set_column(const std::string& name, std::vector<double> v) {
  if (!values.empty() && v.size() != rows())
    throw CsvError(source + ": column '" + name + "' has " + std::to_string(v.size()) +
                   " rows, expected " + std::to_string(rows()));
  const auto it = std::find(columns.begin(), columns.end(), name);
  if (it != columns.end()) {
    values[static_cast<std::size_t>(it - columns.begin())] = std::move(v);
  } else {
    columns.push_back(name);
    values.push_back(std::move(v));
  }
}

std::string meta_path_for(const std::string& csv_path) { return csv_path + ".meta.json"; }

namespace {
std::string trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r");
  const auto e = s.find_last_not_of(" \t\r");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}
}  // namespace

Experiment read_experiment(const std::string& path) { return read_csv(path, required_columns()); }

Experiment read_csv(const std::string& path, const std::vector<std::string>& required) {
  std::ifstream in(path);
  if (!in) throw CsvError(path + ": cannot open");
  Experiment e;
  e.source = path;
  std::string line;
  std::size_t line_no = 0;
  // Header (skip leading comment lines starting with '#').
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line[0] == '#') continue;
    break;
  }
  if (line_no == 0 || trim(line).empty()) throw CsvError(path + ":1: empty file (no header row)");
  {
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {
      cell = trim(cell);
      if (cell.empty())
        throw CsvError(path + ":" + std::to_string(line_no) + ": empty column name");
      if (e.has(cell))
        throw CsvError(path + ":" + std::to_string(line_no) + ": duplicate column '" + cell + "'");
      e.columns.push_back(cell);
    }
  }
  for (const auto& r : required)
    if (!e.has(r)) {
      std::string all;
      for (const auto& c : required) all += (all.empty() ? "" : ",") + c;
      throw CsvError(path + ":" + std::to_string(line_no) + ": missing required column '" + r +
                     "' (need " + all + ")");
    }
  const std::size_t nc = e.columns.size();
  e.values.assign(nc, {});
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line == "\r") continue;
    const char* p = line.c_str();
    for (std::size_t c = 0; c < nc; ++c) {
      char* end = nullptr;
      errno = 0;
      const double v = std::strtod(p, &end);
      if (end == p)
        throw CsvError(path + ":" + std::to_string(line_no) + ": column '" + e.columns[c] +
                       "': not a number");
      e.values[c].push_back(v);
      p = end;
      while (*p == ' ' || *p == '\t' || *p == '\r') ++p;
      if (c + 1 < nc) {
        if (*p != ',')
          throw CsvError(path + ":" + std::to_string(line_no) + ": expected " + std::to_string(nc) +
                         " cells, found " + std::to_string(c + 1));
        ++p;
      }
    }
    if (*p != '\0')
      throw CsvError(path + ":" + std::to_string(line_no) + ": more than " + std::to_string(nc) +
                     " cells");
  }
  const std::string mp = meta_path_for(path);
  std::ifstream mi(mp);
  if (mi) {
    try {
      e.meta = nlohmann::json::parse(mi);
    } catch (const nlohmann::json::parse_error& ex) {
      throw CsvError(mp + ": invalid JSON: " + ex.what());
    } catch (const nlohmann::json::out_of_range& ex) {  // a number beyond double, e.g. 1e309
      throw CsvError(mp + ": invalid JSON: " + ex.what());
    }
  }
  return e;
}

void write_experiment(const Experiment& e, const std::string& path) {
  for (const auto& r : required_columns())
    if (!e.has(r)) throw CsvError(path + ": cannot write: missing required column '" + r + "'");
  std::vector<std::size_t> order;
  for (const auto& r : required_columns())
    order.push_back(static_cast<std::size_t>(std::find(e.columns.begin(), e.columns.end(), r) -
                                             e.columns.begin()));
  for (std::size_t c = 0; c < e.columns.size(); ++c)
    if (std::find(order.begin(), order.end(), c) == order.end()) order.push_back(c);
  FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw CsvError(path + ": cannot write");
  for (std::size_t k = 0; k < order.size(); ++k)
    std::fprintf(f, "%s%s", k ? "," : "", e.columns[order[k]].c_str());
  std::fputc('\n', f);
  const std::size_t n = e.rows();
  for (std::size_t r = 0; r < n; ++r) {
    for (std::size_t k = 0; k < order.size(); ++k)
      std::fprintf(f, "%s%.10g", k ? "," : "", e.values[order[k]][r]);
    std::fputc('\n', f);
  }
  if (std::fclose(f) != 0) throw CsvError(path + ": write failed");
  std::ofstream mo(meta_path_for(path));
  mo << e.meta.dump(2) << "\n";
  if (!mo) throw CsvError(meta_path_for(path) + ": write failed");
}

}  // namespace hasel::io
