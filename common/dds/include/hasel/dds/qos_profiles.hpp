// The rig's QoS profiles, defined ONCE, by name. Writers and readers of a topic use the same
// profile (see TopicTraits<T>::profile in topics.hpp), which guarantees requested/offered
// compatibility; services only layer a partition on top.
//
//   control_stream  best-effort, keep-last 1, volatile, latency budget 0
//                   A late control sample is worthless: never retransmit, never queue, the
//                   newest sample per actuator replaces the previous one.
//   status          reliable, keep-last 1, transient-local
//                   Latest state per instance; a late joiner (monitor, recorder) gets it at once.
//   estop           reliable, keep-last 32, transient-local, latency budget 0
//                   Must arrive, and a service starting after the e-stop must still see it.
//   config          reliable, keep-last 16, transient-local
//                   Run configuration; stored for late-joining recorders.
//   lockstep        reliable, keep-all, volatile, latency budget 0, 1 s max blocking
//                   Handshakes must never be dropped or overwritten (the sim waits for each).
//   event           reliable, keep-all, volatile
//                   Discrete events (load changes): each one counts, none may be merged.
//
// Observers (the recorder, monitors, dashboards, a test watching the bus) read with
// observer_reader_qos(profile), the one observation path. An observer must never be able to
// stop the loop: a reliable reader that stops acknowledging (a stalled, SIGSTOPped or swapped
// out recorder) makes every keep-all writer of its topic wait for it, and a lockstep
// ClockTick/CycleDone write then times out after its 1 s max blocking and ends the run.
//   control_stream, lockstep, event   best-effort, keep-all, volatile: the writer never waits
//                                     for an observer; what an observer misses shows as a gap
//                                     in `seq` (recording::LossCounter counts it)
//   status, estop, config             the writer's reliability and durability (latched state
//                                     reaches a late joiner), keep-all: their writers keep the
//                                     last 1/32/16 samples per instance, so an observer that
//                                     does not acknowledge costs only its own copy, never a write
// recorder_reader_qos() (best-effort, keep-all, volatile) matches every writer profile;
// recorder_reader_qos(profile) is observer_reader_qos(profile).
#pragma once

#include <chrono>
#include <optional>
#include <string_view>

#include "hasel/dds/qos.hpp"

namespace hasel::dds {

enum class Profile { kControlStream, kStatus, kEStop, kConfig, kLockstep, kEvent };

inline constexpr Profile kAllProfiles[] = {Profile::kControlStream, Profile::kStatus,
                                           Profile::kEStop,         Profile::kConfig,
                                           Profile::kLockstep,      Profile::kEvent};

// Stable names, usable in config files and logs.
constexpr std::string_view profile_name(Profile p) {
  switch (p) {
    case Profile::kControlStream:
      return "control_stream";
    case Profile::kStatus:
      return "status";
    case Profile::kEStop:
      return "estop";
    case Profile::kConfig:
      return "config";
    case Profile::kLockstep:
      return "lockstep";
    case Profile::kEvent:
      return "event";
  }
  return "?";
}

inline std::optional<Profile> profile_from_name(std::string_view name) {
  for (Profile p : kAllProfiles) {
    if (profile_name(p) == name) return p;
  }
  return std::nullopt;
}

// The single definition of every profile's values.
inline Qos qos_for(Profile p) {
  using namespace std::chrono_literals;
  switch (p) {
    case Profile::kControlStream:
      return Qos().best_effort().keep_last(1).volatile_durability().latency_budget(0ns);
    case Profile::kStatus:
      return Qos().reliable().keep_last(1).transient_local();
    case Profile::kEStop:
      return Qos().reliable().keep_last(32).transient_local().latency_budget(0ns);
    case Profile::kConfig:
      return Qos().reliable().keep_last(16).transient_local();
    case Profile::kLockstep:
      return Qos().reliable(1s).keep_all().volatile_durability().latency_budget(0ns);
    case Profile::kEvent:
      return Qos().reliable(1s).keep_all().volatile_durability();
  }
  return Qos();
}

inline Qos recorder_reader_qos() { return Qos().best_effort().keep_all().volatile_durability(); }

// True for the profiles whose writers would wait for a reliable reader (keep-all history).
constexpr bool writer_waits_for_readers(Profile p) {
  return p == Profile::kControlStream || p == Profile::kLockstep || p == Profile::kEvent;
}

inline Qos observer_reader_qos(Profile writer_profile) {
  if (writer_waits_for_readers(writer_profile)) return recorder_reader_qos();
  return qos_for(writer_profile).keep_all();
}

inline Qos recorder_reader_qos(Profile writer_profile) {
  return observer_reader_qos(writer_profile);
}

// Named shorthands.
namespace profiles {
inline Qos control_stream() { return qos_for(Profile::kControlStream); }
inline Qos status() { return qos_for(Profile::kStatus); }
inline Qos estop() { return qos_for(Profile::kEStop); }
inline Qos config() { return qos_for(Profile::kConfig); }
inline Qos lockstep() { return qos_for(Profile::kLockstep); }
inline Qos event() { return qos_for(Profile::kEvent); }
inline Qos recorder_reader() { return recorder_reader_qos(); }
}  // namespace profiles

}  // namespace hasel::dds
