#include "hasel/control/reference.hpp"

#include <cmath>

namespace hasel::control {
namespace {
constexpr double kPi = 3.14159265358979323846;

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}
}  // namespace

const char* to_string(SegmentKind k) {
  switch (k) {
    case SegmentKind::kHold:
      return "hold";
    case SegmentKind::kRamp:
      return "ramp";
    case SegmentKind::kStep:
      return "step";
    case SegmentKind::kSine:
      return "sine";
    case SegmentKind::kMultiSine:
      return "multisine";
    case SegmentKind::kChirp:
      return "chirp";
  }
  return "?";
}

Trajectory& Trajectory::push(Segment s, double end_value) {
  require(std::isfinite(s.duration_s) && s.duration_s >= 0, "segment duration must be >= 0");
  s.t0_s = end_t_;
  s.from_m = end_m_;
  end_t_ += s.duration_s;
  end_m_ = end_value;
  segs_.push_back(std::move(s));
  return *this;
}

Trajectory& Trajectory::hold(double duration_s, std::string label) {
  Segment s;
  s.kind = SegmentKind::kHold;
  s.duration_s = duration_s;
  s.label = std::move(label);
  s.to_m = end_m_;
  return push(std::move(s), end_m_);
}

Trajectory& Trajectory::ramp(double to_m, double duration_s, std::string label) {
  require(duration_s > 0, "ramp duration must be > 0");
  Segment s;
  s.kind = SegmentKind::kRamp;
  s.duration_s = duration_s;
  s.to_m = to_m;
  s.label = std::move(label);
  return push(std::move(s), to_m);
}

Trajectory& Trajectory::step(double to_m, double hold_s, std::string label) {
  Segment s;
  s.kind = SegmentKind::kStep;
  s.duration_s = hold_s;
  s.to_m = to_m;
  s.label = std::move(label);
  return push(std::move(s), to_m);
}

Trajectory& Trajectory::sine(double offset_m, double amplitude_m, double frequency_Hz,
                             double duration_s, double phase_rad, std::string label) {
  require(frequency_Hz > 0, "sine frequency must be > 0");
  Segment s;
  s.kind = SegmentKind::kSine;
  s.duration_s = duration_s;
  s.offset_m = offset_m;
  s.components = {{amplitude_m, frequency_Hz, phase_rad}};
  s.label = std::move(label);
  const double w = 2 * kPi * frequency_Hz;
  return push(std::move(s), offset_m + amplitude_m * std::sin(w * duration_s + phase_rad));
}

Trajectory& Trajectory::multisine(double offset_m, std::vector<SineComponent> components,
                                  double duration_s, std::string label) {
  require(!components.empty(), "multisine needs components");
  double end = offset_m;
  for (const auto& c : components) {
    require(c.frequency_Hz > 0, "multisine frequency must be > 0");
    end += c.amplitude_m * std::sin(2 * kPi * c.frequency_Hz * duration_s + c.phase_rad);
  }
  Segment s;
  s.kind = SegmentKind::kMultiSine;
  s.duration_s = duration_s;
  s.offset_m = offset_m;
  s.components = std::move(components);
  s.label = std::move(label);
  return push(std::move(s), end);
}

Trajectory& Trajectory::chirp(double offset_m, double amplitude_m, double f0_Hz, double f1_Hz,
                              double duration_s, double phase_rad, std::string label) {
  require(f0_Hz > 0 && f1_Hz > 0 && duration_s > 0, "chirp needs f0, f1, duration > 0");
  Segment s;
  s.kind = SegmentKind::kChirp;
  s.duration_s = duration_s;
  s.offset_m = offset_m;
  s.chirp_f0_Hz = f0_Hz;
  s.chirp_f1_Hz = f1_Hz;
  s.chirp_amplitude_m = amplitude_m;
  s.chirp_phase_rad = phase_rad;
  s.label = std::move(label);
  const double T = duration_s;
  const double ph = 2 * kPi * (f0_Hz * T + 0.5 * (f1_Hz - f0_Hz) * T) + phase_rad;
  return push(std::move(s), offset_m + amplitude_m * std::sin(ph));
}

RefSample Trajectory::operator()(double t) const {
  RefSample r;
  r.q_m = end_m_;
  if (segs_.empty()) return r;
  if (t < 0) {
    r.q_m = start_m_;
    return r;
  }
  // Segments are few (tens); a linear scan keeps this simple and allocation-free.
  for (std::size_t k = 0; k < segs_.size(); ++k) {
    const Segment& s = segs_[k];
    const bool last = k + 1 == segs_.size();
    if (t >= s.t0_s + s.duration_s && !(last && t == s.t0_s + s.duration_s)) continue;
    const double tau = t - s.t0_s;
    r.segment = static_cast<int>(k);
    switch (s.kind) {
      case SegmentKind::kHold:
        r.q_m = s.from_m;
        break;
      case SegmentKind::kStep:
        r.q_m = s.to_m;
        break;
      case SegmentKind::kRamp: {
        const double rate = (s.to_m - s.from_m) / s.duration_s;
        r.q_m = s.from_m + rate * tau;
        r.dq_mps = rate;
        break;
      }
      case SegmentKind::kSine:
      case SegmentKind::kMultiSine: {
        r.q_m = s.offset_m;
        for (const auto& c : s.components) {
          const double w = 2 * kPi * c.frequency_Hz;
          const double ph = w * tau + c.phase_rad;
          r.q_m += c.amplitude_m * std::sin(ph);
          r.dq_mps += c.amplitude_m * w * std::cos(ph);
          r.ddq_mps2 -= c.amplitude_m * w * w * std::sin(ph);
        }
        break;
      }
      case SegmentKind::kChirp: {
        // phase(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2T)) + phi
        const double k_rate = (s.chirp_f1_Hz - s.chirp_f0_Hz) / s.duration_s;
        const double ph =
            2 * kPi * (s.chirp_f0_Hz * tau + 0.5 * k_rate * tau * tau) + s.chirp_phase_rad;
        const double w = 2 * kPi * (s.chirp_f0_Hz + k_rate * tau);
        const double dw = 2 * kPi * k_rate;
        const double A = s.chirp_amplitude_m;
        r.q_m = s.offset_m + A * std::sin(ph);
        r.dq_mps = A * w * std::cos(ph);
        r.ddq_mps2 = A * (dw * std::cos(ph) - w * w * std::sin(ph));
        break;
      }
    }
    return r;
  }
  r.q_m = end_m_;
  return r;
}

Trajectory parse_trajectory(const nlohmann::json& j, double start_m, const std::string& source) {
  if (!j.is_array() || j.empty())
    throw std::invalid_argument(source + ": reference: must be a non-empty array of segments");
  Trajectory tr(start_m);
  for (std::size_t i = 0; i < j.size(); ++i) {
    const auto& s = j[i];
    const std::string where = source + ": reference[" + std::to_string(i) + "]";
    if (!s.is_object()) throw std::invalid_argument(where + ": must be an object");
    auto num = [&](const char* key) -> double {
      if (!s.contains(key)) throw std::invalid_argument(where + "." + key + ": missing");
      if (!s[key].is_number()) throw std::invalid_argument(where + "." + key + ": not a number");
      const double v = s[key].get<double>();
      if (!std::isfinite(v)) throw std::invalid_argument(where + "." + key + ": not finite");
      return v;
    };
    auto opt = [&](const char* key, double dflt) { return s.contains(key) ? num(key) : dflt; };
    auto positive = [&](const char* key) {
      const double v = num(key);
      if (!(v > 0)) throw std::invalid_argument(where + "." + key + ": must be > 0");
      return v;
    };
    const std::string type = s.value("type", "");
    const std::string label = s.value("label", "");
    const double deg = kPi / 180.0;
    try {
      if (type == "hold") {
        tr.hold(positive("duration_s"), label);
      } else if (type == "ramp") {
        tr.ramp(num("to_m"), positive("duration_s"), label);
      } else if (type == "step") {
        tr.step(num("to_m"), positive("duration_s"), label);
      } else if (type == "sine") {
        const double f = positive("frequency_Hz");
        const double d = s.contains("periods") ? positive("periods") / f : positive("duration_s");
        tr.sine(num("offset_m"), num("amplitude_m"), f, d, opt("phase_deg", 0) * deg, label);
      } else if (type == "multisine") {
        if (!s.contains("components") || !s["components"].is_array())
          throw std::invalid_argument(where + ".components: missing or not an array");
        std::vector<SineComponent> cs;
        for (const auto& c : s["components"]) {
          if (!c.contains("amplitude_m") || !c.contains("frequency_Hz"))
            throw std::invalid_argument(where + ".components: needs amplitude_m, frequency_Hz");
          cs.push_back({c["amplitude_m"].get<double>(), c["frequency_Hz"].get<double>(),
                        c.value("phase_deg", 0.0) * deg});
        }
        tr.multisine(num("offset_m"), cs, positive("duration_s"), label);
      } else if (type == "chirp") {
        tr.chirp(num("offset_m"), num("amplitude_m"), positive("f0_Hz"), positive("f1_Hz"),
                 positive("duration_s"), opt("phase_deg", 0) * deg, label);
      } else {
        throw std::invalid_argument(where + ".type: unknown segment type '" + type +
                                    "' (hold, ramp, step, sine, multisine, chirp)");
      }
    } catch (const nlohmann::json::exception& e) {
      throw std::invalid_argument(where + ": " + e.what());
    }
  }
  return tr;
}

}  // namespace hasel::control
