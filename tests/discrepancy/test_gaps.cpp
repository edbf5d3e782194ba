// Records with lost rows (gaps.hpp): short gaps filled and masked, long gaps split at a steady
// hold, refused (with the row) where the voltage moves; effect-free records with 1.2 % of their
// rows removed (and one split) are diagnosable and give no_discrepancy, the report saying what
// was done.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <set>
#include <string>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/discrepancy/gaps.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/io/experiment_csv.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
using hasel::io::Experiment;

namespace {

/// The record without the given rows.
Experiment without_rows(const Experiment& e, const std::set<std::size_t>& drop) {
  Experiment o = e;
  for (auto& col : o.values) {
    std::vector<double> kept;
    for (std::size_t k = 0; k < col.size(); ++k)
      if (!drop.count(k)) kept.push_back(col[k]);
    col = std::move(kept);
  }
  return o;
}

/// 1.2 % of the rows lost in runs of 1-3 (as a loaded recorder loses them), never the first or
/// last rows.
std::set<std::size_t> lost_rows(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<std::size_t> at(5, n - 10);
  std::uniform_int_distribution<int> run(1, 3);
  std::set<std::size_t> drop;
  while (drop.size() < static_cast<std::size_t>(0.012 * static_cast<double>(n))) {
    const std::size_t k = at(rng);
    const int r = run(rng);
    for (int j = 0; j < r; ++j) drop.insert(k + static_cast<std::size_t>(j));
  }
  return drop;
}

Experiment clean_record(int profile, double duration_s, unsigned seed) {
  auto e = hd::synthetic_record(hi::synthetic_truth(), {}, 0.2, profile, duration_s, 200.0, 5000,
                                1e-6, 2e-6, seed);
  e.source = "gappy.csv";
  return e;
}

}  // namespace

TEST(GapRepair, ShortGapsAreFilledAndTheirIntervalsReturned) {
  const auto e = clean_record(0, 10.0, 11);
  const auto drop = lost_rows(e.rows(), 5);
  const auto g = without_rows(e, drop);
  // As recorded, the record is refused as unevenly sampled (with the row).
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  EXPECT_THROW(hi::prepare_experiment(g, po), hi::DataError);
  const auto rep = hd::repair_gaps(g);
  ASSERT_EQ(rep.segments.size(), 1u);
  EXPECT_EQ(rep.gaps_split, 0u);
  EXPECT_EQ(rep.rows_filled, drop.size());
  EXPECT_EQ(rep.segments[0].rows(), e.rows());
  EXPECT_EQ(rep.filled[0].size(), rep.gaps_filled);
  EXPECT_NE(rep.note.find("filled by linear interpolation"), std::string::npos) << rep.note;
  // Evenly sampled again; the time column restored exactly, V interpolated linearly.
  const auto& t = rep.segments[0].column("t_s");
  const auto& t0 = e.column("t_s");
  for (std::size_t k = 0; k < t.size(); ++k) ASSERT_NEAR(t[k], t0[k], 1e-9) << k;
  EXPECT_NO_THROW(hi::prepare_experiment(rep.segments[0], po));
  // A record without gaps is returned as it is, with no note.
  const auto same = hd::repair_gaps(e);
  EXPECT_TRUE(same.note.empty());
  EXPECT_EQ(same.segments[0].rows(), e.rows());
}

TEST(GapRepair, ALongGapSplitsAtASteadyHoldAndIsRefusedWhileTheVoltageMoves) {
  const auto e = clean_record(0, 10.0, 11);
  const auto& t = e.column("t_s");
  const auto& v = e.column("v_V");
  // Find a steady stretch (V constant over 0.3 s) and a moving one (V changes between samples).
  std::size_t steady = 0, moving = 0;
  for (std::size_t k = 100; k + 100 < t.size(); ++k) {
    const double dv = std::abs(v[k + 60] - v[k]);
    if (!steady && dv < 1e-9 && std::abs(v[k]) > 1000) steady = k;
    if (!moving && std::abs(v[k + 1] - v[k]) > 20) moving = k;
  }
  ASSERT_GT(steady, 0u);
  ASSERT_GT(moving, 0u);
  // 40 rows lost inside the 5 kV hold (V the same on both sides); 40 rows lost up to 4 samples
  // into a 50 ms ramp (10 samples), so the record resumes while V still moves.
  std::set<std::size_t> hold_gap, ramp_gap;
  for (std::size_t j = 0; j < 40; ++j) {
    hold_gap.insert(steady + 100 + j);
    ramp_gap.insert(moving - 36 + j);
  }
  const auto rep = hd::repair_gaps(without_rows(e, hold_gap));
  ASSERT_EQ(rep.segments.size(), 2u);
  EXPECT_EQ(rep.gaps_split, 1u);
  EXPECT_EQ(rep.segments[0].rows() + rep.segments[1].rows(), e.rows() - 40);
  EXPECT_NE(rep.segments[1].source.find("gappy.csv ["), std::string::npos);
  EXPECT_NE(rep.note.find("segments"), std::string::npos) << rep.note;
  try {
    hd::repair_gaps(without_rows(e, ramp_gap));
    FAIL() << "a long gap while the voltage moves must be refused";
  } catch (const hi::DataError& ex) {
    const std::string m = ex.what();
    std::printf("%s\n", m.c_str());
    EXPECT_NE(m.find("gappy.csv"), std::string::npos) << m;
    EXPECT_NE(m.find("data row"), std::string::npos) << m;
    EXPECT_NE(m.find("--max-gap"), std::string::npos) << m;
  }
  // With a larger limit the same gap is filled instead.
  hd::GapOptions go;
  go.max_fill_rows = 50;
  EXPECT_EQ(hd::repair_gaps(without_rows(e, ramp_gap), go).segments.size(), 1u);
}

// The window, the hold before a gap, the segments' load masses and the short segments: a gap
// outside [t_begin, t_end) is not repaired (nor refused); a gap whose voltage is the same on both
// sides but that follows a ramp by less than steady_s is refused; the segment after a split
// carries the load mass of its first row; a segment shorter than min_segment_rows is left out,
// and the note says so.
TEST(GapRepair, WindowHoldBeforeTheGapSegmentMassesAndShortSegments) {
  auto e = clean_record(0, 10.0, 11);
  const std::vector<double> t = e.column("t_s"), v = e.column("v_V");  // copies: e gains a column
  std::size_t steady = 0, moving = 0, ramp_end = 0;
  for (std::size_t k = 100; k + 100 < t.size(); ++k) {
    if (!steady && std::abs(v[k + 60] - v[k]) < 1e-9 && std::abs(v[k]) > 1000) steady = k;
    if (!moving && std::abs(v[k + 1] - v[k]) > 20) moving = k;
    // The last row of a ramp, then V constant for 0.3 s.
    if (!ramp_end && k > 0 && std::abs(v[k] - v[k - 1]) > 20 && std::abs(v[k + 60] - v[k]) < 1e-9)
      ramp_end = k;
  }
  ASSERT_GT(steady, 0u);
  ASSERT_GT(moving, 0u);
  ASSERT_GT(ramp_end, 0u);
  std::set<std::size_t> ramp_gap, after_ramp, hold_gap;
  for (std::size_t j = 0; j < 40; ++j) {
    ramp_gap.insert(moving - 36 + j);
    after_ramp.insert(ramp_end + 1 + j);
    hold_gap.insert(steady + 100 + j);
  }
  // The window ends before the gap in the ramp: nothing to repair there.
  hd::GapOptions win;
  win.t_end_s = t[moving - 40];
  const auto cut = hd::repair_gaps(without_rows(e, ramp_gap), win);
  ASSERT_EQ(cut.segments.size(), 1u);
  EXPECT_EQ(cut.gaps_split, 0u);
  EXPECT_DOUBLE_EQ(cut.segments[0].column("t_s").back(), t[moving - 41]);
  // Resumed at the voltage it left, steady after it, but 0 s after a ramp: refused.
  EXPECT_THROW(hd::repair_gaps(without_rows(e, after_ramp)), hi::DataError);
  // Load masses: 0.2 kg, 0.35 kg from just before the long gap in the hold.
  e.columns.push_back("load_mass_kg");
  e.values.emplace_back(e.rows(), 0.2);
  for (std::size_t k = steady + 90; k < e.rows(); ++k) e.values.back()[k] = 0.35;
  const auto split = hd::repair_gaps(without_rows(e, hold_gap));
  ASSERT_EQ(split.segments.size(), 2u);
  EXPECT_DOUBLE_EQ(split.segments[0].meta.value("load_mass_kg", 0.0), 0.2);
  EXPECT_DOUBLE_EQ(split.segments[1].meta.value("load_mass_kg", 0.0), 0.35);
  // The window ends 20 rows after the gap: that segment is left out, with a note.
  hd::GapOptions short_tail;
  short_tail.t_end_s = t[steady + 160];
  const auto one = hd::repair_gaps(without_rows(e, hold_gap), short_tail);
  ASSERT_EQ(one.segments.size(), 1u);
  EXPECT_EQ(one.segments_dropped, 1u);
  EXPECT_EQ(one.segments[0].source, "gappy.csv");
  EXPECT_NE(one.note.find("left out"), std::string::npos) << one.note;
}

// The effect-free records with 1.2 % of their rows lost (fit and held out) and, in the fit
// record, a long gap in a hold: diagnosable, the filled samples masked, the segment after the
// long gap simulated from its hold, verdict no_discrepancy, the notes in the report.
TEST(GapRepair, AnEffectFreeRecordWithLostRowsIsNoDiscrepancy) {
  const auto a = clean_record(0, 10.0, 11);
  auto b =
      hd::synthetic_record(hi::synthetic_truth(), {}, 0.2, 1, 6.0, 200.0, 5000, 1e-6, 2e-6, 12);
  b.source = "gappy_hold.csv";
  // The fit record also loses 40 rows (0.2 s) inside its 5 kV hold: split into two segments.
  auto drop_a = lost_rows(a.rows(), 5);
  for (std::size_t k = 400; k < 440; ++k) drop_a.insert(k);
  const auto ra = hd::repair_gaps(without_rows(a, drop_a));
  const auto rb = hd::repair_gaps(without_rows(b, lost_rows(b.rows(), 6)));
  std::printf("%s\n%s\n", ra.note.c_str(), rb.note.c_str());
  ASSERT_EQ(ra.segments.size(), 2u);
  ASSERT_EQ(rb.segments.size(), 1u);
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  hd::DiagnoseOptions o;
  std::vector<hi::PreparedExperiment> fit, hold;
  for (std::size_t s = 0; s < ra.segments.size(); ++s) {
    fit.push_back(hi::prepare_experiment(ra.segments[s], po));
    o.filled_gaps[fit.back().source] = ra.filled[s];
  }
  hold.push_back(hi::prepare_experiment(rb.segments[0], po));
  o.filled_gaps[hold[0].source] = rb.filled[0];
  o.num_threads = 1;
  o.data_notes = {ra.note, rb.note};
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  hasel::model::ModelFile mf;
  mf.params = hi::synthetic_truth();
  const auto d = hd::diagnose(mf, fit, hold, o);
  EXPECT_EQ(d.verdict, "no_discrepancy") << d.suggestion;
  ASSERT_GE(d.notes.size(), 2u);
  EXPECT_EQ(d.notes[0], ra.note);
  // Every fit sample whose window (one fit interval either side) touches a filled interval is
  // masked in the report's series.
  ASSERT_EQ(d.experiments.size(), 3u);
  std::size_t masked_in_gaps = 0, in_gaps = 0;
  for (std::size_t s = 0; s < 2; ++s) {
    const auto& R = d.experiments[s];
    EXPECT_EQ(R.source, fit[s].source);
    EXPECT_TRUE(R.consistent_with_noise) << R.source;
    const double dt = 1.0 / R.fit_rate_Hz;
    for (std::size_t k = 0; k < R.t.size(); ++k)
      for (const auto& [lo, hi_t] : ra.filled[s])
        if (R.t[k] + dt > lo && R.t[k] - dt < hi_t) {
          ++in_gaps;
          masked_in_gaps += R.q_valid[k] == 0;
        }
  }
  EXPECT_GT(in_gaps, 0u);
  EXPECT_EQ(masked_in_gaps, in_gaps);
}
