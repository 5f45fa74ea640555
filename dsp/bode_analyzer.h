// Streaming Bode analysis of a swept-sine test: reference (table angle or rate) and response (IMU
// rate), each a uniformly sampled stream on model time, in, Bode points out, as soon as the data
// around the instant each analysis frequency was swept has arrived. No scales x samples matrix
// is ever formed: a point costs a few window-length inner products (dsp/morlet.h).
//
// Methods
//  - same_instant (the default): for analysis frequency f_k, find the instant b_k at which the
//    reference's instantaneous frequency is f_k (coarse from dsp/sweep_tracker.h, then Newton
//    steps on the wavelet phase derivative), read BOTH channels there, and give the point the
//    reference's measured instantaneous frequency at b_k. The ratio of two coefficients taken at
//    the same instant and scale is H(f_inst) whatever the wavelet's own spectral weight is.
//  - paper: each channel's own maximum of |W| over time at the scale of f_k, as the paper does;
//    magnitude = ratio of the two maxima, and the point is given the scale's frequency. The
//    paper does not say how two phases read at different instants (seconds apart in a slow
//    sweep) are compared; the raw difference includes the sweep's own phase advance between
//    them (tens of radians). We read the phase of both channels at the response's maximum,
//    which gives the phase of H at the frequency swept then: too little lag where the response
//    falls, as the paper's -40.544 vs -41.300 deg. Kept for comparison with the paper.
//
// Windows: for same_instant the default window is chirp-matched, sigma_t = 1/sqrt(2*pi*|df/dt|)
// (equal spread in time and frequency for the local sweep rate), held between w0_min and w0_max;
// a fixed w0 can be forced. paper uses w0 = 5 unless told otherwise.
//
// Envelope correction (same_instant): the response's coefficient is the reference's seen
// through H: W_resp(b) = integral h(s) W_ref(b - s) ds exactly, and along a sweep W_ref(b - s) is
// not W_ref(b) times a phase (its envelope slopes as the window meets the chirp, an angle's
// amplitude falls with frequency). With D = d ln W_ref / db = eps + j w and s = j w, to first
// order in the sweep
//     R = W_resp / W_ref = H + eps * dH/ds + (1/2) * dD/db * d2H/ds2,
// and, differentiating along the sweep, R' = dH/ds * D', R'' = d2H/ds2 * D'^2 + dH/ds * D''.
// Every quantity
// is measured in the point's own window (the coefficients carry their b-derivatives), so the
// analyser subtracts the two terms per point. Uncorrected, the first is a magnitude bias of
// eps * group delay (2e-4 dB for 1.25 ms in a 60 s sweep), the second a phase bias of about
// (1/2) * Im D' * (group delay)^2, large at a sharp resonance.
//
// Angle reference: its rate coefficient is dW/db (exactly the coefficient of d(angle)/dt), so no
// finite difference and no j*2*pi*f approximation of a non-stationary signal is involved.
#pragma once

#include <array>
#include <complex>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "dsp/morlet.h"
#include "dsp/multirate_stream.h"
#include "dsp/sweep_tracker.h"

namespace sweepbench::dsp {

enum class BodeMethod { same_instant, paper };
enum class ReferenceQuantity { angle, rate };

struct BodeOptions {
  BodeMethod method = BodeMethod::same_instant;
  ReferenceQuantity reference = ReferenceQuantity::rate;
  double f_min_hz = 1.0;
  double f_max_hz = 180.0;
  int n_points = 400;           // log-spaced analysis frequencies over [f_min, f_max]
  double w0 = 0.0;              // > 0 forces a constant w0; 0 = the method's default
  double w0_min = 12.0;         // chirp-matched window bounds (same_instant)
  double w0_max = 400.0;        // (the chirp-matched window is the noise-optimal one: analysis.md)
  double min_coverage = 0.995;  // a point whose window is cut by the record's ends is flagged
  // An angle's rate coefficient dW/db picks up a boundary term angle(edge) * kernel(edge) where
  // the window is cut, so an angle reference needs (almost) the whole window.
  double min_coverage_angle = 0.99999;
  double nyquist_sigmas = 4.0;  // same_instant: f + this * sigma_f below each stream's Nyquist
  double min_snr_db = 20.0;
  // The envelope correction (below); off gives the plain same-instant ratio (a comparator).
  bool envelope_correction = true;
};

// Variances a point's noise makes per unit noise density of each channel: magnitude (dB^2) and
// phase (deg^2).
struct VariancePerDensity {
  double mag_per_reference = 0.0;
  double phase_per_reference = 0.0;
  double mag_per_response = 0.0;
  double phase_per_response = 0.0;
  // {magnitude dB^2, phase deg^2} for the given densities
  std::pair<double, double> at(double reference_density, double response_density) const;
  bool known() const { return mag_per_reference != 0.0 || mag_per_response != 0.0; }
};

// The noise behind a point's sigma, per channel: the noise density the probes measured near
// the point (two-sided, in the channel's own units^2 per Hz: deg^2/Hz for an angle, (deg/s)^2/Hz
// for a rate), and the variances one unit of that density makes through the point's window and
// envelope correction (propagated exactly for locally white noise: dsp/bode_analyzer.cpp).
// summarise_bode() pools the densities of neighbouring points (one point's probes are only a
// few degrees of freedom), sets the points' sigmas from the pooled densities, and smooths the
// envelope correction across neighbouring points where its noise matters (bode_metrics.h):
// for that it needs the plain ratio's variances and the correction's own, q = ratio /
// raw_ratio - 1 (Re q counted as magnitude in dB^2, Im q as phase in deg^2).
struct PointNoise {
  double reference_psd = 0.0;
  double response_psd = 0.0;
  int reference_probes = 0;  // probes that fitted (0: the density is unknown here)
  int response_probes = 0;
  VariancePerDensity ratio;       // the point's ratio, as reported
  VariancePerDensity raw_ratio;   // the plain ratio
  VariancePerDensity correction;  // q alone
  // sigma from the given densities: {magnitude dB, phase deg}
  std::pair<double, double> sigmas(double reference_density, double response_density) const;
};

struct BodePoint {
  double f_hz = 0.0;               // instantaneous frequency of the point (same_instant) or scale's
  double t_s = 0.0;                // instant read (same_instant: both channels; paper: reference's)
  double t_response_s = 0.0;       // instant the response was read (differs only for paper)
  std::complex<double> ratio;      // response / reference rate, complex, bias-corrected (below)
  std::complex<double> raw_ratio;  // the same before the envelope correction
  double envelope_rate_per_s = 0.0;  // eps = d ln|W_ref rate| / db at the point
  double sweep_rate_hz_per_s = 0.0;  // local df/dt of the sweep
  double mag_db = 0.0;
  double phase_deg = 0.0;        // wrapped to (-180, 180] here; bode_metrics unwraps
  double w0 = 0.0;               // the window used, as w0 = 2*pi*f*sigma_t
  double snr_db = 0.0;           // combined estimate of both channels (see bode_analyzer.cpp)
  double mag_sigma_db = 0.0;     // 1-sigma noise uncertainty (this point's own probes; pooled
  double phase_sigma_deg = 0.0;  // over neighbours by summarise_bode)
  PointNoise noise;
  double coverage = 0.0;  // the lower of both channels' window coverage
  // The window is cut by the record's ends, alike in both channels and within its error bound,
  // and the point kept (BodeAnalyzer::judge): its noise probes saw the record's abrupt end, so
  // summarise_bode leaves it out of the noise pool and of the correction's smoothing.
  bool window_cut = false;
  bool valid = false;
  std::string reason;  // why not valid ("" if valid)
};

class BodeAnalyzer {
 public:
  // Throws std::invalid_argument for inconsistent options.
  BodeAnalyzer(const BodeOptions& options, StreamGrid reference, StreamGrid response);

  // Consecutive samples of each stream in its grid (NaN for a missing sample).
  void push_reference(std::span<const double> values);
  void push_response(std::span<const double> values);
  // No more data will come: evaluate what is still pending with what there is.
  void finish();

  // Points completed since the last call, in increasing frequency. They replace whatever the
  // caller holds from index `first` on: a point computed before the motion started, on
  // "cycles" of the feedback's noise that the tracker later dropped, is computed again at the
  // sweep's real passage (the caller's copy from `first` on is stale). See append_to().
  struct Batch {
    std::size_t first = 0;  // index (in frequencies_hz()) of points[0]
    std::vector<BodePoint> points;
    // all[first..] = points: the caller's list of every point so far, brought up to date.
    void append_to(std::vector<BodePoint>& all) const;
  };
  Batch take_new_points();

  const SweepTracker& tracker() const { return tracker_; }
  const StreamGrid& reference_grid() const { return reference_.grid(); }
  const StreamGrid& response_grid() const { return response_.grid(); }
  const std::vector<double>& frequencies_hz() const { return f_targets_hz_; }
  std::size_t points_done() const { return next_to_compute_; }
  // Peak number of buffered samples (both channels), for memory accounting.
  std::size_t peak_buffered_samples() const { return peak_buffered_; }

 private:
  double sigma_for(double f_hz, double rate_hz_per_s) const;
  double data_needed_until_s(double f_hz, double b_s) const;
  bool schedule_next();
  // The instant the sweep passed f (false if it has not yet).
  bool passage_s(double f_hz, double* b_s) const;
  void compute_ready(bool final);
  // After the tracker dropped knots: computes again, from the first one, the points whose
  // passage has moved.
  void revisit_computed();
  BodePoint compute_same_instant(double f_hz, double b_s) const;
  BodePoint compute_paper(double f_hz) const;
  struct Reading {
    MorletCoefficient c;  // W, dW/db, d2W/db2 of the stream itself (level gain divided out)
    double noise = 0.0;   // noise level in the same units as the (rate) coefficient
    double psd = 0.0;     // the stream's own noise density near f (two-sided, units^2/Hz)
    int probes = 0;
  };
  // Reads at the coarsest pyramid level that suits f and sigma (see multirate_stream.h).
  // spread_hz: the width of the swept signal's ridge in this window (the noise probes keep
  // clear of it).
  Reading read(const MultirateStream& stream, double f_hz, double b_s, double sigma_t_s,
               bool derivative, double spread_hz) const;
  void propagate_noise(BodePoint& p, const std::array<std::complex<double>, 4>& x,
                       const std::array<std::complex<double>, 3>& y, double sigma_t_s,
                       int reference_order) const;
  static void fill_quality(BodePoint& p, std::complex<double> ref_rate, double ref_noise,
                           std::complex<double> resp, double resp_noise);
  // f_target_hz: the analysis frequency the point was computed for (its window was sized there).
  void judge(BodePoint& p, double f_target_hz) const;
  void trim();

  BodeOptions options_;
  MultirateStream reference_;
  MultirateStream response_;
  SweepTracker tracker_;
  std::vector<double> f_targets_hz_;
  std::vector<double> b_targets_s_;  // scheduled instants (same_instant), by target index
  std::size_t next_to_schedule_ = 0;
  std::size_t next_to_compute_ = 0;
  std::vector<BodePoint>
      ready_;  // computed, not yet taken: indices [next_to_compute_ - size, next_to_compute_)
  std::size_t tracker_drops_seen_ = 0;
  std::size_t peak_buffered_ = 0;
  bool finished_ = false;
};

// The whole analysis of two complete streams (on `analyzer`'s grids), fed in time order in
// blocks of the reference as a live run would; every point, in increasing frequency.
std::vector<BodePoint> feed_streams(BodeAnalyzer& analyzer,
                                    std::span<const double> reference_values,
                                    std::span<const double> response_values,
                                    std::size_t block_samples);

// Convenience: feed_streams on a new analyzer.
std::vector<BodePoint> analyze_streams(const BodeOptions& options, StreamGrid reference,
                                       std::span<const double> reference_values,
                                       StreamGrid response, std::span<const double> response_values,
                                       std::size_t block_samples = 4096);

}  // namespace sweepbench::dsp
