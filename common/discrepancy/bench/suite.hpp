// Synthetic evaluation suite of the discrepancy workflow (bench_discrepancy --suite).
//
// Cases in forms and sizes that differ from the unit tests (tests/discrepancy): every
// catalogue effect at a small and a large size, fitted on staircase / random-step records and
// held out on chirps / triangles, with other masses, noise levels, voltages, rates and seeds;
// records without any effect; effects outside the catalogue. Prints one line per case, the
// naming accuracy, the false-discovery rate and the confusion table.
#pragma once

#include <string>

namespace hasel::discrepancy::bench {

/// quick: one size per effect; only: run the cases whose label contains it; verbose: print
/// the diagnosis' progress. Returns 0 (figures are printed; no pass/fail).
int run_suite(bool quick, int threads, const std::string& only = "", bool verbose = false);

}  // namespace hasel::discrepancy::bench
