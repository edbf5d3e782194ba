// Experiment records prepared for identification: validated, laser dropouts and outliers
// masked, decimated, differentiated (Savitzky-Golay), noise levels estimated.
//
// Bad data is rejected with DataError("<file>: <what is wrong>"): non-finite values, too few
// samples, unequal sampling, no excitation, no load mass, too much of the record masked.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/io/experiment_csv.hpp"

namespace hasel::identify {

class DataError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct PrepareOptions {
  /// Decimate (boxcar average over blocks, which is also the anti-alias filter) to at most
  /// this rate [Hz]. 0 keeps the native rate.
  double target_rate_Hz = 500.0;
  /// Load mass [kg]; 0 takes "load_mass_kg" from the .meta.json sidecar.
  double load_mass_kg = 0.0;
  /// Keep only [t_begin, t_end) of the record (seconds of the file's t_s; end <= begin: all).
  double t_begin_s = 0.0;
  double t_end_s = 0.0;
  /// Savitzky-Golay smoothing differentiator: window length [s] (rounded to 2 half + 1
  /// working samples, half >= order/2 + 1) and polynomial order. 80 ms / order 6 keeps both the
  /// smoothing bias and the noise of qddot below 1 % of the force range at 500 Hz, 1 um noise.
  double sg_window_s = 0.08;
  int sg_order = 6;
  /// Laser rails on the raw channel `laser_raw_V` (used when the column exists) [V].
  double rail_low_V = 0.1;
  double rail_high_V = 9.9;
  /// Outliers: deviation from the running median (7 native samples) beyond this and beyond
  /// 10 noise sigmas [m].
  double outlier_abs_m = 5e-4;
  /// q below this is a dropout (the stroke cannot be negative beyond noise) [m].
  double min_plausible_q_m = -1e-3;
  /// Masked native samples are widened by this many samples on each side.
  int mask_dilate = 2;
  /// Contact threshold for the force fit (q below is "on the rest stop", where an unknown
  /// contact force acts); 0: max(10 sigma_q, 1 % of the stroke range) [m].
  double contact_threshold_m = 0.0;
  /// Leave out of the force fit the samples whose Savitzky-Golay window contains a kink or a
  /// jump of the voltage: there F_e is instantaneous while the smoothed qddot is not.
  bool mask_voltage_kinks = true;
  /// Subtract the voltage monitor's reading at zero command (needs the v_cmd_V column).
  bool subtract_voltage_offset = true;
  /// Rest samples for the baseline: |v| below this fraction of the largest |v|, and at least
  /// baseline_settle_s after the voltage last exceeded it.
  double baseline_v_fraction = 0.02;
  double baseline_settle_s = 0.5;
  std::size_t min_samples = 50;
  /// Minimum voltage variation for "excitation" [V].
  double min_voltage_range_V = 10.0;
};

struct PreparedExperiment {
  std::string source;
  double mass_kg = 0;
  double dt_s = 0;                        ///< working sample interval
  std::vector<double> t, v, q, i;         ///< working-rate samples (i offset-corrected)
  std::vector<std::uint8_t> q_valid;      ///< laser sample usable
  std::vector<std::uint8_t> force_valid;  ///< usable for the force fit (window clean, no contact)
  std::vector<double> qdot, qddot;        ///< Savitzky-Golay derivatives (0 where unusable)
  std::vector<double> vdot;               ///< Savitzky-Golay dv/dt
  /// Charge from the integrated, offset-corrected current, detrended so that it vanishes at
  /// the low-voltage samples (used with ChargeSource::kCurrent) [C].
  std::vector<double> Q_int;
  /// Baseline of q at the rest samples (voltage ~0 and settled): a line d0 + d1 (t - t[0])
  /// fitted by least squares (the rate only when the rest samples span at least half the
  /// record; else the offset alone). Reported, and the output error's drift term starts from it;
  /// the force fit uses q - baseline (the geometry sees the actuator's stroke, not the sensor's).
  double baseline_offset_m = 0, baseline_rate_m_per_s = 0;
  std::size_t baseline_samples = 0;
  std::vector<double> q_force;  ///< q minus the baseline, for the force fit [m]
  /// Voltage monitor offset: median v_V where the command v_cmd_V is 0 (when the column
  /// exists), subtracted from v [V].
  double voltage_offset_V = 0;
  bool has_voltage_command = false;
  /// Current monitor at its limit: largest |i| at the native rate and the fraction of working
  /// samples within 10 % of it while the voltage slews (the amplifier is current-limited there;
  /// the voltage monitor still measures what the actuator sees).
  double current_peak_A = 0;
  double current_limited_fraction = 0;
  double sigma_q_m = 0;         ///< noise of q (MAD of second differences)
  double sigma_i_A = 0;         ///< noise of i
  double current_offset_A = 0;  ///< subtracted from i (median at quiet samples)
  std::size_t native_samples = 0;
  std::size_t native_masked = 0;  ///< dropouts and outliers found at the native rate
  int decimation = 1;

  std::size_t size() const { return t.size(); }
};

/// Validates and prepares one record. Throws DataError naming `e.source`.
PreparedExperiment prepare_experiment(const io::Experiment& e, const PrepareOptions& opt = {});

/// The median (the upper one of an even count; 0 for none).
double median(std::vector<double> x);
/// Whether an interval d between two rows is the record's interval dt, within the 1 % that
/// prepare_experiment allows (uniform sampling).
bool same_interval(double d, double dt);
/// Reads the CSV (and sidecar) and prepares it.
PreparedExperiment load_experiment(const std::string& path, const PrepareOptions& opt = {});

/// Savitzky-Golay coefficients for the derivative `deriv` at the centre of a 2 half + 1 window
/// (unit sample spacing; divide by h^deriv).
std::vector<double> savgol_coefficients(int half, int order, int deriv);

/// Robust noise standard deviation of a sampled signal: 1.4826 MAD of second differences
/// / sqrt(6), over consecutive valid samples.
double noise_sigma(const std::vector<double>& x, const std::vector<std::uint8_t>* valid = nullptr);

/// The paper's fit metric (Section IV-B): 100 (1 - ||y - yhat|| / ||y - mean y||) [%], over
/// samples with mask != 0 (all when mask is null).
double fit_percent(const std::vector<double>& y, const std::vector<double>& yhat,
                   const std::vector<std::uint8_t>* mask = nullptr);

}  // namespace hasel::identify
