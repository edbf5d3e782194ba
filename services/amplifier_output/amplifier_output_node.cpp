#include "amplifier_output_node.hpp"

#include <algorithm>
#include <cmath>

#include "hasel/dds/strings.hpp"

namespace hasel::services {

void AmplifierOutputNode::activate(int64_t now_ns) {
  if (estop_) return;
  active_ = true;
  last_cmd_rx_ns_ = now_ns;  // the watchdog counts from activation
}

namespace {
constexpr const char* kNoCommandYet = "active: no command yet";
}  // namespace

void AmplifierOutputNode::deactivate() { active_ = false; }

bool AmplifierOutputNode::reject(uint64_t& counter, const char* why) {
  ++counter;
  ++rejected_;
  reason_ = why;
  return false;
}

bool AmplifierOutputNode::on_command(const msg::VoltageCommand& c, int64_t now_ns,
                                     CommandWriter writer) {
  if (c.actuator_id != cfg_.actuator_id) return false;
  if (writer.handle != 0 && !writer.authorised) {
    return reject(rejected_writer_, "rejected command from an unauthorised writer");
  }
  if (writer.handle != 0 && pinned_ != 0 && writer.handle != pinned_) {
    return reject(rejected_writer_, "rejected command from a second writer");
  }
  if (writer.handle != 0 && pinned_ == 0 && released_ != 0 && writer.handle != released_ &&
      static_cast<__int128>(now_ns) - released_at_ns_ <
          static_cast<__int128>(kRepinGracePeriods) * cfg_.period_ns) {
    return reject(rejected_writer_,
                  "rejected command from a second writer while the pinned one may come back");
  }
  if (!std::isfinite(c.v_cmd_V)) return reject(rejected_value_, "rejected non-finite command");
  if (c.v_cmd_V < 0.0 || c.v_cmd_V > cfg_.v_max_V) {
    return reject(rejected_value_, "rejected command outside [0, v_max_V]");
  }
  // 128 bits: any two int64 times differ by less than 2^64.
  const __int128 age = static_cast<__int128>(now_ns) - c.source_time_ns;
  const __int128 T = cfg_.period_ns;
  if (age > T * cfg_.stale_periods) return reject(rejected_time_, "rejected stale command");
  if (-age > T * cfg_.future_periods)
    return reject(rejected_time_, "rejected command from the future");
  target_V_ = c.v_cmd_V;
  last_cmd_rx_ns_ = now_ns;
  last_cmd_src_ns_ = c.source_time_ns;
  have_cmd_ = true;
  if (writer.handle != 0) pinned_ = writer.handle;
  return true;
}

void AmplifierOutputNode::on_estop(const msg::EStop& e) {
  if (!e.latched) return;  // latched until restart: a release does not re-arm the output
  if (e.actuator_id != cfg_.actuator_id && e.actuator_id != hasel_ALL_ACTUATORS) return;
  estop(std::string("e-stop from ") + std::string(dds::get_string(e.source)) + ": " +
        std::string(dds::get_string(e.reason)));
}

void AmplifierOutputNode::estop(const std::string& reason) {
  if (estop_) return;
  estop_ = true;
  active_ = false;
  reason_ = reason;
}

AmplifierOutputNode::Output AmplifierOutputNode::step(int64_t now_ns) {
  const double T = static_cast<double>(cfg_.period_ns) * 1e-9;
  double dt = T;
  if (stepped_) {
    const __int128 gap = static_cast<__int128>(now_ns) - last_step_ns_;
    if (gap > static_cast<__int128>(cfg_.period_ns) * cfg_.dac_deadline_periods) {
      // The DAC side has meanwhile fallen back to 0 V: start from there, not from a value
      // that is no longer applied (a step up after the gap).
      out_V_ = 0.0;
      ++dac_gaps_;
    }
    dt = std::clamp(static_cast<double>(gap) * 1e-9, 0.0, T);
  }
  stepped_ = true;
  last_step_ns_ = now_ns;
  const auto toward = [&](double target, double rate) {
    const double d = target - out_V_;
    const double lim = rate * dt;
    out_V_ = std::fabs(d) <= lim ? target : out_V_ + (d > 0 ? lim : -lim);
  };
  if (estop_) {
    state_ = hasel_AMPLIFIER_ESTOP;
    toward(0.0, cfg_.ramp_down_V_per_s);
  } else if (!active_) {
    state_ = hasel_AMPLIFIER_INACTIVE;
    reason_ = "inactive";
    out_V_ = 0.0;
  } else if (!have_cmd_) {
    // Active, armed by the first accepted command: until then the target is 0 V, so there is
    // no output to take down, and waiting for the controller's first command is no trip.
    state_ = hasel_AMPLIFIER_ACTIVE;
    reason_ = kNoCommandYet;
    out_V_ = 0.0;
  } else if (static_cast<__int128>(now_ns) - last_cmd_rx_ns_ >
             static_cast<__int128>(cfg_.watchdog_periods) * cfg_.period_ns) {
    if (state_ != hasel_AMPLIFIER_WATCHDOG) {
      ++trips_;
      reason_ = "watchdog: no fresh command";
    }
    state_ = hasel_AMPLIFIER_WATCHDOG;
    if (pinned_ != 0) {  // the writer fell silent: after the grace its successor may take over
      released_ = pinned_;
      released_at_ns_ = now_ns;
    }
    pinned_ = 0;
    toward(0.0, cfg_.ramp_down_V_per_s);
  } else {
    // "active" on entering the state (or on the first command): a rejection's reason stays in
    // the status until then, so a reader of AmplifierStatus sees why a command was refused.
    if (state_ != hasel_AMPLIFIER_ACTIVE || reason_ == kNoCommandYet) reason_ = "active";
    state_ = hasel_AMPLIFIER_ACTIVE;
    toward(target_V_, cfg_.slew_V_per_s);
  }
  if (state_ != hasel_AMPLIFIER_ACTIVE && out_V_ < 1e-9) out_V_ = 0.0;
  Output o{};
  o.dac.seq = o.status.seq = seq_++;
  o.dac.sample_time_ns = o.status.sample_time_ns = now_ns;
  o.dac.source_time_ns = o.status.source_time_ns = have_cmd_ ? last_cmd_src_ns_ : now_ns;
  o.dac.actuator_id = o.status.actuator_id = cfg_.actuator_id;
  o.dac.dac_V = std::clamp(out_V_ / cfg_.gain_V_per_V, 0.0, cfg_.dac_max_V);
  o.status.state = state_;
  o.status.output_V = o.dac.dac_V * cfg_.gain_V_per_V;
  dds::set_string_truncated(o.status.reason, reason_);
  o.status.watchdog_trips = trips_;
  o.status.rejected_commands = rejected_;
  o.status.rejected_writer = rejected_writer_;
  return o;
}

}  // namespace hasel::services
