// Records with gaps (rows lost by a loaded recorder): short gaps filled, long ones split.
//
// A gap is an interval between two consecutive rows of m times the record's median interval
// dt (m an integer >= 2, within 1 % of dt, as the uniform-sampling check allows): m - 1 rows
// are missing. Up to `max_fill_rows` missing rows are filled by linear interpolation of every
// column (the load_mass_kg column holds its previous value). The filled values are a guess,
// not data (for a record whose V is held between samples, "v_between_samples": "hold", the
// commands of the lost rows are unknown too): the filled interval is returned so that the diagnosis
// masks the stroke and current samples it touches (their values are not data). A longer gap splits
// the record into evenly sampled segments; each is diagnosed as its own record, simulated from
// the static equilibrium at its first voltage, which is only its state when it resumes the
// hold the gap interrupted (V steady over `steady_s` before the gap and over `steady_s` after
// it, at the same voltage, within `steady_fraction` of the record's largest |V|): a segment
// that starts while V moves, or at another voltage than before the gap, is refused with the
// row (cut the record with --t-begin / --t-end or raise --max-gap). Each segment's load mass
// is the record's at its first row (the load_mass_kg column, or the sidecar's load_mass_kg and
// load_changes; the changes before the segment are dropped from its sidecar). Only the window
// [t_begin_s, t_end_s) is repaired (as prepare_experiment cuts it; t_end_s <= t_begin_s: the
// whole record); a segment with fewer than `min_segment_rows` rows is dropped, with a note.
// An interval that is not a whole multiple of dt is refused as
// before (prepare_experiment: "unequal sampling").
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "hasel/io/experiment_csv.hpp"

namespace hasel::discrepancy {

struct GapOptions {
  int max_fill_rows = 10;         ///< longest run of missing rows filled by interpolation
  double steady_s = 0.05;         ///< a segment after a long gap must start steady this long
  double steady_fraction = 0.01;  ///< of the record's largest |V|
  double t_begin_s = 0.0, t_end_s = 0.0;  ///< the window (PrepareOptions' t_begin_s, t_end_s)
  std::size_t min_segment_rows = 50;      ///< shorter segments are dropped (PrepareOptions)
};

struct GapRepair {
  std::vector<io::Experiment>
      segments;  ///< one, or one per long gap + 1 (source "<file> [t0-t1 s]")
  /// Per segment: the filled intervals (t of the row before, t of the row after) [s].
  std::vector<std::vector<std::pair<double, double>>> filled;
  std::size_t gaps_filled = 0, rows_filled = 0, gaps_split = 0, segments_dropped = 0;
  double median_dt_s = 0;
  std::string note;  ///< what was done, for the report (empty: the record had no gap)
};

/// Throws identify::DataError naming the file and the data row on a gap that cannot be repaired.
GapRepair repair_gaps(const io::Experiment& e, const GapOptions& opt = {});

}  // namespace hasel::discrepancy
