// Run health: the figures of a run (the services' summaries, the recording's losses, the
// tracking error) against thresholds, and the verdict every run ends with (docs/rig.md, "Run
// health verdict").
//
// The thresholds are the `health` section of a deployment file (hasel launch) or of a rig
// configuration (hasel rig, and each service's own summary):
//   max_deadline_miss_fraction  deadline misses / samples of any real-time statistic of a
//                               service summary (schedule lateness, ADC -> DAC, ...)  0.01
//   max_watchdog_trips          amplifier watchdog trips while the run was on (a trip still
//                               in force when the amplifier exits is forgiven only when it
//                               tripped at most kEndTripWindowS before the run's end: the
//                               end of the commands; one that began mid-run counts)      0
//   max_stale_commands          commands the amplifier rejected as stale / future      0
//   max_recorder_lost_fraction  per topic: its samples missing from the recording (gaps,
//                               head) over the samples it should hold (received + lost),
//                               so a low-rate topic cannot vanish inside the losses of a
//                               fast one; a topic the run writes with no row is all lost.
//                               The observation path is best-effort, so a loaded machine
//                               costs rows (counted), never the run                   0.01
//   max_tracking_rms_m          RMS tracking error where a reference exists [m]    0.0002
//                               (Fig. 8 with IDA-PBC + IA: 0.031 mm, docs/controller.md)
//   max_security_refusals       per secured service: the participants DDS Security refused
//                               (unauthenticated, or not authenticated), and separately
//                               the remote writers/readers access control refused      0
//   enforce                     false: the verdict is printed but the run's exit status
//                               does not depend on it                               true
// A verdict with no check at all (no summary found, nothing recorded) fails: it judged nothing.
// No DDS: JSON in, JSON out.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "hasel/deploy/section_error.hpp"

namespace hasel::deploy {

struct HealthThresholds {
  double max_deadline_miss_fraction = 0.01;
  uint64_t max_watchdog_trips = 0;
  uint64_t max_stale_commands = 0;
  double max_recorder_lost_fraction = 0.01;
  double max_tracking_rms_m = 0.2e-3;
  uint64_t max_security_refusals = 0;
  bool enforce = true;
};

/// A bad `health` section: `key` is the member ("max_watchdog_trips"), `what` the problem.
class HealthConfigError : public SectionConfigError {
 public:
  HealthConfigError(std::string key, const std::string& what)
      : SectionConfigError("health", std::move(key), what) {}
};

/// The thresholds of a `health` object (absent keys: the defaults above). Unknown keys, wrong
/// types, negative or non-finite values throw HealthConfigError.
HealthThresholds parse_health(const nlohmann::json& section);

/// The `health` section of a whole configuration object, or the defaults when it has none.
HealthThresholds health_of(const nlohmann::json& config);

/// One figure against its threshold.
struct HealthCheck {
  std::string what;  ///< "controller-0 adc_to_command deadline misses"
  double value = 0;  ///< the measured figure
  double limit = 0;  ///< the threshold it may not exceed
  std::string unit;  ///< "" (counts), "fraction", "m"
  bool ok() const { return value <= limit; }
};

/// A watchdog trip in force at the amplifier's exit that began at most this long before the
/// run's end (the plant's STOPPING, or the stop signal) is the end of the commands, not a fault.
constexpr double kEndTripWindowS = 0.25;

/// The recording's losses of one topic (summed over its streams: writers and instances).
struct TopicLoss {
  std::string topic;
  uint64_t lost = 0;      ///< gaps and head: samples written that have no row
  uint64_t received = 0;  ///< rows
};

class Verdict {
 public:
  void add(HealthCheck c) { checks_.push_back(std::move(c)); }
  /// The figures of one service summary (the JSON a service prints as "<instance> summary").
  void add_summary(const std::string& instance, const nlohmann::json& summary,
                   const HealthThresholds& t);
  /// One check per topic: its lost / (lost + received) against max_recorder_lost_fraction;
  /// every topic of `expected` (those the run's services write) without a row fails.
  void add_recorder_losses(const std::vector<TopicLoss>& topics,
                           const std::vector<std::string>& expected, const HealthThresholds& t);
  /// `what` names the figure (one per actuator in a fleet: "actuator 3 tracking RMS error").
  void add_tracking_rms(double rms_m, const HealthThresholds& t,
                        const std::string& what = "tracking RMS error");
  /// A figure that could not be had (a summary missing from a log, say): a failure.
  void add_missing(const std::string& what) { missing_.push_back(what); }
  /// Something the reader of the verdict should know that passes or fails nothing (an e-stop
  /// during the run): printed under the verdict line either way.
  void add_note(const std::string& what) { notes_.push_back(what); }
  const std::vector<std::string>& notes() const { return notes_; }

  bool pass() const;
  const std::vector<HealthCheck>& checks() const { return checks_; }
  /// {"pass":..,"exceeded":[..],"missing":[..],"checks":N[,"notes":[..]]}
  nlohmann::json to_json() const;
  /// Lines "<who>: health: PASS (N checks)" / "<who>: health: FAIL: <figure> = v > limit ...".
  std::vector<std::string> lines(const std::string& who) const;

 private:
  std::vector<HealthCheck> checks_;
  std::vector<std::string> missing_;
  std::vector<std::string> notes_;
};

/// Exit status of a run whose verdict failed (hasel rig, hasel launch).
constexpr int kUnhealthyExit = 4;

}  // namespace hasel::deploy
