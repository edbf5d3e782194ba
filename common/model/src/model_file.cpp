#include "hasel/model/model_file.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <utility>
#include <vector>

#include "hasel/model/geometry.hpp"
#include "hasel/model/hasel_model.hpp"

namespace hasel::model {
namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& source, const std::string& key, const std::string& what) {
  throw ModelFileError(source + ": key '" + key + "': " + what);
}

const json& object_at(const json& j, const std::string& key, const std::string& source,
                      const std::string& path) {
  const std::string full = path.empty() ? key : path + "." + key;
  if (!j.contains(key)) fail(source, full, "missing");
  const json& v = j.at(key);
  if (!v.is_object()) fail(source, full, std::string("expected an object, got ") + v.type_name());
  return v;
}

double number_at(const json& j, const std::string& key, const std::string& source,
                 const std::string& path, bool required = true, double fallback = 0.0) {
  const std::string full = path + "." + key;
  if (!j.contains(key)) {
    if (required) fail(source, full, "missing");
    return fallback;
  }
  const json& v = j.at(key);
  if (!v.is_number()) fail(source, full, std::string("expected a number, got ") + v.type_name());
  const double x = v.get<double>();
  if (!std::isfinite(x)) fail(source, full, "not a finite number");
  return x;
}

SpringDamper spring_at(const json& j, const std::string& key, const std::string& source) {
  const json& s = object_at(j, key, source, "springs");
  const std::string path = "springs." + key;
  SpringDamper o;
  o.phi1_m_per_kg = number_at(s, "phi1_m_per_kg", source, path);
  o.phi0_m = number_at(s, "phi0_m", source, path);
  o.theta1_N_per_m2 = number_at(s, "theta1_N_per_m2", source, path);
  o.theta0_N_per_m = number_at(s, "theta0_N_per_m", source, path);
  o.lambda1_Ns_per_m2 = number_at(s, "lambda1_Ns_per_m2", source, path);
  o.lambda0_Ns_per_m = number_at(s, "lambda0_Ns_per_m", source, path);
  return o;
}

json spring_json(const SpringDamper& s) {
  return {{"phi1_m_per_kg", s.phi1_m_per_kg},         {"phi0_m", s.phi0_m},
          {"theta1_N_per_m2", s.theta1_N_per_m2},     {"theta0_N_per_m", s.theta0_N_per_m},
          {"lambda1_Ns_per_m2", s.lambda1_Ns_per_m2}, {"lambda0_Ns_per_m", s.lambda0_Ns_per_m}};
}

}  // namespace

void validate(const ModelParams& p, const std::string& source) {
  auto positive = [&](double x, const char* key) {
    if (!std::isfinite(x)) fail(source, key, "not a finite number");
    if (!(x > 0)) fail(source, key, "must be positive, got " + std::to_string(x));
  };
  positive(p.L_p_m, "geometry.L_p_m");
  positive(p.L_e_m, "geometry.L_e_m");
  positive(p.w_m, "geometry.w_m");
  positive(p.t_m, "geometry.t_m");
  positive(p.A_m2, "geometry.A_m2");
  positive(p.n_pouches, "geometry.n_pouches");
  positive(p.eps_r, "electrical.eps_r");
  positive(p.eps_0_F_per_m, "electrical.eps_0_F_per_m");
  positive(p.r_ohm, "electrical.r_ohm");
  positive(p.g_m_per_s2, "environment.g_m_per_s2");
  if (std::floor(p.n_pouches) != p.n_pouches)
    fail(source, "geometry.n_pouches", "must be a whole number");
  const bool arc = p.kind == GeometryKind::kArc;
  if (arc && 3.14159265358979323846 * p.A_m2 >= p.L_p_m * p.L_p_m)
    fail(source, "geometry.A_m2",
         "a lens of area A cannot be made from arcs of length L_p (geometry.kind \"arc\" needs "
         "pi A < L_p^2)");
  if (!arc && 4.0 * p.A_m2 > p.L_p_m * p.L_p_m)
    fail(source, "geometry.A_m2",
         "a diamond of area A cannot be made from a pouch of length L_p (needs 4A <= L_p^2)");
  if (p.L_e_m > p.L_p_m)
    fail(source, "geometry.L_e_m", "electrode longer than the pouch (needs L_e <= L_p)");
  if (!arc && 4.0 * p.A_m2 == p.L_p_m * p.L_p_m)
    fail(source, "geometry.A_m2", "the pouch is a square at rest: no stroke is possible");
  if (p.n_pouches > kMaxPouches) {
    fail(source, "geometry.n_pouches",
         "a stack of " + std::to_string(p.n_pouches) + " pouches (at most " +
             std::to_string(static_cast<int>(kMaxPouches)) + ")");
  }
  // Stiffness k(q) = theta1 q + theta0 on the pouch's stroke range [0, full zip], damping
  // b(l) = lambda1 l + lambda0 on the spring lengths that range visits (params.hpp; the same
  // range identification keeps admissible): both linear, so their ends bound them. A spring
  // that pushes (k <= 0) or a damper that feeds energy in (b < 0) is not a physical actuator.
  const double q_zip = full_zip_stroke(p);
  const auto g_rest = pouch_geometry(p, 0.0), g_zip = pouch_geometry(p, q_zip);
  for (const auto& [name, s] :
       {std::pair<const char*, const SpringDamper&>{"v", p.v}, {"h", p.h}}) {
    const std::string path = std::string("springs.") + name;
    const bool vertical = name[0] == 'v';
    const double l_rest = vertical ? g_rest.l_v : g_rest.l_h;
    const double l_zip = vertical ? g_zip.l_v : g_zip.l_h;
    const double l_lo = std::min(l_rest, l_zip), l_hi = std::max(l_rest, l_zip);
    for (double qu : {0.0, q_zip}) {
      const double k = s.theta1_N_per_m2 * qu + s.theta0_N_per_m;
      if (!(k > 0)) {
        fail(source, path + ".theta0_N_per_m",
             "stiffness theta1 q + theta0 = " + std::to_string(k) +
                 " N/m at q = " + std::to_string(qu) + " m (must be > 0 on the stroke range [0, " +
                 std::to_string(q_zip) + "] m)");
      }
    }
    for (double l : {l_lo, l_hi}) {
      const double b = s.lambda1_Ns_per_m2 * l + s.lambda0_Ns_per_m;
      // Rounding of lambda1 l + lambda0 at an end where b = 0 exactly is not a violation.
      const double tol = 1e-12 * (std::abs(s.lambda1_Ns_per_m2 * l) + std::abs(s.lambda0_Ns_per_m));
      if (!(b >= -tol)) {
        fail(source, path + ".lambda0_Ns_per_m",
             "damping lambda1 l + lambda0 = " + std::to_string(b) +
                 " N s/m at l = " + std::to_string(l) +
                 " m (must be >= 0 on the spring lengths of the stroke "
                 "range, [" +
                 std::to_string(l_lo) + ", " + std::to_string(l_hi) + "] m)");
      }
    }
  }
  // Energy at rest (q = 0, p = 0, Q = 0; 1 kg so p^2 / 2m = 0) and at full zip must be finite: e.g.
  // a rest length phi0 = 1e308 gives H = inf in every row.
  const HaselModelT<double> model(p, 1.0);
  for (double q : {0.0, model.full_zip_stroke()}) {
    const double H = model.hamiltonian({q, 0.0, 0.0});
    if (!std::isfinite(H)) {
      fail(source, "springs",
           "the energy H at q = " + std::to_string(q) +
               " m is not finite (check phi0_m, theta*, the geometry)");
    }
  }
}

namespace {

// The keys a model file may have, per object ("" = top level). A key not listed is a typo or a
// setting this build does not know: an error, never ignored.
const std::vector<std::pair<std::string, std::vector<std::string>>>& known_keys() {
  static const std::vector<std::pair<std::string, std::vector<std::string>>> k = {
      {"",
       {"schema", "description", "geometry", "electrical", "environment", "springs", "effects"}},
      {"geometry", {"kind", "L_p_m", "L_e_m", "w_m", "t_m", "A_m2", "n_pouches"}},
      {"electrical", {"eps_r", "eps_0_F_per_m", "r_ohm"}},
      {"environment", {"g_m_per_s2"}},
      {"springs", {"v", "h"}},
      {"springs.v",
       {"phi1_m_per_kg", "phi0_m", "theta1_N_per_m2", "theta0_N_per_m", "lambda1_Ns_per_m2",
        "lambda0_Ns_per_m"}},
      {"springs.h",
       {"phi1_m_per_kg", "phi0_m", "theta1_N_per_m2", "theta0_N_per_m", "lambda1_Ns_per_m2",
        "lambda0_Ns_per_m"}},
  };
  return k;
}

void reject_unknown_keys(const json& j, const std::string& source) {
  for (const auto& [path, keys] : known_keys()) {
    const json* o = &j;
    for (size_t a = 0; !path.empty() && a != std::string::npos;) {
      const size_t b = path.find('.', a);
      const std::string part = path.substr(a, b == std::string::npos ? b : b - a);
      if (!o->is_object() || !o->contains(part)) {
        o = nullptr;
        break;
      }
      o = &o->at(part);
      a = b == std::string::npos ? b : b + 1;
    }
    if (!o || !o->is_object()) continue;  // missing / wrong type: reported where it is read
    for (const auto& [k, v] : o->items()) {
      if (std::find(keys.begin(), keys.end(), k) == keys.end()) {
        fail(source, path.empty() ? k : path + "." + k, "unknown key");
      }
    }
  }
}

}  // namespace

ModelFile parse_model(const json& j, const std::string& source) {
  if (!j.is_object()) throw ModelFileError(source + ": expected a JSON object at top level");
  reject_unknown_keys(j, source);
  ModelFile m;
  m.source = source;
  if (j.contains("description")) {
    if (!j["description"].is_string()) fail(source, "description", "expected a string");
    m.description = j["description"].get<std::string>();
  }
  if (j.contains("schema") && j["schema"] != "hasel-model/1")
    fail(source, "schema", "unknown schema (expected \"hasel-model/1\")");
  const json& g = object_at(j, "geometry", source, "");
  const json& e = object_at(j, "electrical", source, "");
  ModelParams& p = m.params;
  if (g.contains("kind")) {
    const json& k = g.at("kind");
    if (!k.is_string())
      fail(source, "geometry.kind", std::string("expected a string, got ") + k.type_name());
    const std::string kind = k.get<std::string>();
    if (kind == "diamond") {
      p.kind = GeometryKind::kDiamond;
    } else if (kind == "arc") {
      p.kind = GeometryKind::kArc;
    } else {
      fail(source, "geometry.kind",
           "unknown kind \"" + kind + "\" (expected \"diamond\" or \"arc\")");
    }
  }
  p.L_p_m = number_at(g, "L_p_m", source, "geometry");
  p.L_e_m = number_at(g, "L_e_m", source, "geometry");
  p.w_m = number_at(g, "w_m", source, "geometry");
  p.t_m = number_at(g, "t_m", source, "geometry");
  p.A_m2 = number_at(g, "A_m2", source, "geometry");
  p.n_pouches = number_at(g, "n_pouches", source, "geometry");
  p.eps_r = number_at(e, "eps_r", source, "electrical");
  p.eps_0_F_per_m = number_at(e, "eps_0_F_per_m", source, "electrical", false, 8.854e-12);
  p.r_ohm = number_at(e, "r_ohm", source, "electrical");
  if (j.contains("environment")) {
    const json& env = object_at(j, "environment", source, "");
    p.g_m_per_s2 = number_at(env, "g_m_per_s2", source, "environment", false, 9.81);
  }
  const json& springs = object_at(j, "springs", source, "");
  p.v = spring_at(springs, "v", source);
  p.h = spring_at(springs, "h", source);
  if (j.contains("effects")) {
    if (!j["effects"].is_array()) fail(source, "effects", "expected an array");
    m.effects = j["effects"];
  }
  validate(p, source);
  return m;
}

ModelFile load_model_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ModelFileError(path + ": cannot open model file");
  json j;
  try {
    j = json::parse(in);
  } catch (const json::parse_error& ex) {
    // Translate the byte offset into a line number so the message points at the place.
    std::ifstream again(path);
    std::string text((std::istreambuf_iterator<char>(again)), std::istreambuf_iterator<char>());
    std::size_t line = 1;
    for (std::size_t k = 0; k < text.size() && k < ex.byte; ++k) line += text[k] == '\n';
    throw ModelFileError(path + ":" + std::to_string(line) + ": invalid JSON: " + ex.what());
  } catch (const json::exception& ex) {  // e.g. a number literal that overflows a double
    throw ModelFileError(path + ": invalid JSON: " + ex.what());
  }
  return parse_model(j, path);
}

json to_json(const ModelFile& m) {
  const ModelParams& p = m.params;
  json j;
  j["schema"] = "hasel-model/1";
  j["description"] = m.description;
  j["geometry"] = {{"L_p_m", p.L_p_m}, {"L_e_m", p.L_e_m}, {"w_m", p.w_m},
                   {"t_m", p.t_m},     {"A_m2", p.A_m2},   {"n_pouches", p.n_pouches}};
  if (p.kind == GeometryKind::kArc) j["geometry"]["kind"] = "arc";  // default "diamond" implied
  j["electrical"] = {{"eps_r", p.eps_r}, {"eps_0_F_per_m", p.eps_0_F_per_m}, {"r_ohm", p.r_ohm}};
  j["environment"] = {{"g_m_per_s2", p.g_m_per_s2}};
  j["springs"] = {{"v", spring_json(p.v)}, {"h", spring_json(p.h)}};
  j["effects"] = m.effects;
  return j;
}

void save_model_file(const ModelFile& m, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw ModelFileError(path + ": cannot write model file");
  out << to_json(m).dump(2) << "\n";
  if (!out) throw ModelFileError(path + ": write failed");
}

ModelParams default_rig_params() {
  ModelParams p;  // geometry and electrical defaults of params.hpp (Table I, L_e and A chosen)
  p.n_pouches = 10;
  const double L_v = rest_length_lv(p);
  const double L_h = pouch_geometry(p, 0.0).l_h;
  // Vertical spring: rest length shortened in proportion to the load so that, at q = 0 and
  // V = 0, it carries 90 % of the weight through the lever dl_v/dq (the rest is carried by the
  // fully extended pouch, the contact at q = 0). This is the role the paper gives xi(m).
  p.v.theta0_N_per_m = 15.0;
  p.v.theta1_N_per_m2 = 500.0;
  p.v.lambda0_Ns_per_m = 2.0;
  p.v.lambda1_Ns_per_m2 = 50.0;
  p.v.phi0_m = L_v;
  p.v.phi1_m_per_kg = -0.9 * p.g_m_per_s2 / (p.v.theta0_N_per_m * -pouch_geometry(p, 0.0).dlv_dq);
  p.h.theta0_N_per_m = 7.0;
  p.h.theta1_N_per_m2 = 500.0;
  p.h.lambda0_Ns_per_m = 2.0;
  p.h.lambda1_Ns_per_m2 = 100.0;
  p.h.phi0_m = L_h;
  p.h.phi1_m_per_kg = 0.0;
  return p;
}

}  // namespace hasel::model
