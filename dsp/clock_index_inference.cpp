// Sample-index inference for streams with timestamps only (see dsp/clock_index_inference.h):
// period from an arrival-phase periodogram, slots from local clock lines, then checks that
// reject what is not a uniform stream.
#include "dsp/clock_index_inference.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "dsp/clock_fit_internal.h"
#include "dsp/robust_stats.h"

namespace sweepbench::dsp {
namespace {

using clock_detail::kInf;
using clock_detail::stride_for;
using clock_detail::to_string_g;

const std::string kNotUniform = "timestamps are not a uniform stream: ";

// Samples behind each local clock line, and the window of the sustained-skipping check.
constexpr std::size_t kWindow = 1024;

struct PhasePeak {
  double f_hz = 0.0;
  double resultant = 0.0;     // |mean exp(2 pi i f tau)| at the peak, 1 = perfectly regular
  double second = 0.0;        // best resultant outside the peak's main lobe
  double phase_cycles = 0.0;  // samples sit at f * tau = k + phase_cycles
};

// Periodogram of arrival phases, tau[j] relative to the chunk's first sample, over the grid
// f_lo + m * df. Uses a rotation recurrence (four samples interleaved for throughput) rather
// than a sin/cos per grid point.
PhasePeak phase_periodogram(const double* tau, std::size_t n, double f_lo, double df,
                            std::size_t grid, std::size_t guard_bins) {
  std::vector<double> sr(grid, 0.0), si(grid, 0.0);
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  std::size_t j = 0;
  for (; j < n; j += 4) {
    const std::size_t lanes = std::min<std::size_t>(4, n - j);
    double zr[4] = {0, 0, 0, 0}, zi[4] = {0, 0, 0, 0}, wr[4] = {1, 1, 1, 1}, wi[4] = {0, 0, 0, 0};
    for (std::size_t l = 0; l < lanes; ++l) {
      zr[l] = std::cos(kTwoPi * f_lo * tau[j + l]);
      zi[l] = std::sin(kTwoPi * f_lo * tau[j + l]);
      wr[l] = std::cos(kTwoPi * df * tau[j + l]);
      wi[l] = std::sin(kTwoPi * df * tau[j + l]);
    }
    for (std::size_t m = 0; m < grid; ++m) {
      double accr = 0.0, acci = 0.0;
      for (std::size_t l = 0; l < 4; ++l) {
        accr += zr[l];
        acci += zi[l];
        const double r = zr[l] * wr[l] - zi[l] * wi[l];
        zi[l] = zr[l] * wi[l] + zi[l] * wr[l];
        zr[l] = r;
      }
      sr[m] += accr;
      si[m] += acci;
    }
  }
  PhasePeak peak;
  std::size_t best = 0;
  double best_p = -1.0;
  for (std::size_t m = 0; m < grid; ++m) {
    const double p = sr[m] * sr[m] + si[m] * si[m];
    if (p > best_p) {
      best_p = p;
      best = m;
    }
  }
  double second_p = 0.0;
  for (std::size_t m = 0; m < grid; ++m) {
    const std::size_t distance = m > best ? m - best : best - m;
    if (distance > guard_bins) second_p = std::max(second_p, sr[m] * sr[m] + si[m] * si[m]);
  }
  const double nd = static_cast<double>(n);
  peak.f_hz = f_lo + static_cast<double>(best) * df;
  peak.resultant = std::sqrt(best_p) / nd;
  peak.second = std::sqrt(second_p) / nd;
  peak.phase_cycles = std::atan2(si[best], sr[best]) / kTwoPi;
  return peak;
}

// Nearest integer (ties to even) for |x| < 2^51, which slot numbers always are: adding and
// subtracting 1.5 * 2^52 rounds in the FPU's default mode. std::round is a library call on
// baseline x86-64, and this runs once or twice per sample.
double nearest_integer(double x) {
  constexpr double kShifter = 6755399441055744.0;  // 1.5 * 2^52
  return (x + kShifter) - kShifter;
}

// Times relative to the first sample: 1e9 s timestamps would waste the mantissa.
struct Times {
  const double* t;
  double t0;
  double operator[](std::size_t i) const { return t[i] - t0; }
};

// Least-squares clock line over assigned samples [lo, hi): tau = tau_c + period * (k - k_c).
struct LocalLine {
  double k_c = 0.0;
  double tau_c = 0.0;
  double period = 0.0;
  double inv_period = 0.0;
  double slot(double tau) const { return k_c + (tau - tau_c) * inv_period; }
  double residual(double tau, double k) const { return tau - (tau_c + period * (k - k_c)); }
};

// Two lanes of a 2-double vector (SSE2 / NEON through GCC/Clang vector extensions): lane 0 takes
// the even samples and the odd last one, lane 1 the odd ones, exactly as
// clock_detail::for_each_two_lanes orders them, so the sums are bit for bit those of the scalar
// two-lane loop at half the instructions (this runs over every sample about a dozen times).
using Vec2 [[gnu::vector_size(16)]] = double;

Vec2 load2(const double* p) {
  Vec2 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// One pass, sums shifted by the window's first sample (small numbers, no cancellation).
LocalLine fit_local(const Times& tau, const std::vector<double>& k, std::size_t lo, std::size_t hi,
                    double fallback_period) {
  const double k0 = k[lo], tau0 = tau[lo];
  const Vec2 k0v = {k0, k0}, t0v = {tau.t0, tau.t0}, tau0v = {tau0, tau0};
  Vec2 s[4] = {};  // {k, tau, k^2, k tau} sums, one lane per parity
  const std::size_t n = hi - lo;
  std::size_t j = 0;
  for (; j + 2 <= n; j += 2) {
    const Vec2 dk = load2(&k[lo + j]) - k0v;
    const Vec2 dt = (load2(tau.t + lo + j) - t0v) - tau0v;
    s[0] += dk;
    s[1] += dt;
    s[2] += dk * dk;
    s[3] += dk * dt;
  }
  if (j < n) {
    const double dk = k[lo + j] - k0, dt = tau[lo + j] - tau0;
    s[0][0] += dk;
    s[1][0] += dt;
    s[2][0] += dk * dk;
    s[3][0] += dk * dt;
  }
  const double sk = s[0][0] + s[0][1], st = s[1][0] + s[1][1];
  const double skk = s[2][0] + s[2][1], skt = s[3][0] + s[3][1];
  const double count = static_cast<double>(hi - lo);
  LocalLine line;
  const double mk = sk / count, mt = st / count;
  const double vkk = skk - sk * mk, vkt = skt - sk * mt;
  line.k_c = k0 + mk;
  line.tau_c = tau0 + mt;
  line.period = vkk > 0.0 ? vkt / vkk : fallback_period;
  line.inv_period = 1.0 / line.period;
  return line;
}

// First chunk of `length` samples with few gaps (span close to length periods); else the
// chunk with the shortest span.
std::size_t pick_chunk(const Times& tau, std::size_t n, std::size_t length, double period) {
  std::size_t best = 0;
  double best_span = kInf;
  for (std::size_t s = 0; s + length <= n; ++s) {
    const double span = tau[s + length - 1] - tau[s];
    if (span <= 1.5 * static_cast<double>(length - 1) * period) return s;
    if (span < best_span) {
      best_span = span;
      best = s;
    }
  }
  return best;
}

// Times of a chunk relative to its first sample.
std::vector<double> chunk_times(const Times& tau, std::size_t start, std::size_t length) {
  std::vector<double> out(length);
  for (std::size_t i = 0; i < length; ++i) out[i] = tau[start + i] - tau[start];
  return out;
}

// At least 3 samples, all finite, times strictly increasing.
void check_times(std::span<const double> t_s) {
  const std::size_t n = t_s.size();
  if (n < 3) {
    throw std::invalid_argument(kNotUniform + "need at least 3 timestamps, got " +
                                std::to_string(n));
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(t_s[i])) [[unlikely]] {
      throw std::invalid_argument(kNotUniform + "non-finite time at sample " + std::to_string(i));
    }
    if (i > 0 && !(t_s[i] > t_s[i - 1])) [[unlikely]] {
      throw std::invalid_argument(kNotUniform + "time does not increase at sample " +
                                  std::to_string(i) + " (" + to_string_g(t_s[i]) + " s after " +
                                  to_string_g(t_s[i - 1]) + " s)");
    }
  }
}

// The period's periodogram peak and the chunk of samples it came from.
struct PeriodEstimate {
  PhasePeak peak;
  std::size_t chunk = 0;      // first sample of the chunk
  std::size_t chunk_len = 0;  // its length
  double df = 0.0;            // grid spacing of the periodogram (Hz)
};

// Period, first guess: median difference (ignores gaps while they are fewer than half). Then an
// arrival-phase periodogram over a first chunk: gaps do not disturb it, and it averages the
// jitter of many samples instead of trusting single differences. Too little coherence, or a
// rival peak nearly as strong, means too few samples to tell: look at more (up to 1024), then
// give up (std::invalid_argument).
PeriodEstimate coarse_period(const Times& tau, std::size_t n, std::vector<double>& buffer) {
  const std::size_t d_stride = stride_for(n - 1, 65536);
  for (std::size_t i = 1; i < n; i += d_stride) buffer.push_back(tau[i] - tau[i - 1]);
  const double period_guess = median_inplace(buffer);

  constexpr std::size_t kMaxChunk = 1024;
  PeriodEstimate e;
  e.chunk_len = std::min<std::size_t>(n, 256);
  double coherence_needed = 0.0;
  for (;;) {
    e.chunk = pick_chunk(tau, n, e.chunk_len, period_guess);
    const double span = tau[e.chunk + e.chunk_len - 1] - tau[e.chunk];
    const double f_lo = 1.0 / (1.3 * period_guess);
    const double f_hi = 1.0 / (0.55 * period_guess);
    // Grid fine enough that the phase error across the chunk stays below 0.1 cycle.
    e.df = std::max(0.2 / span, (f_hi - f_lo) / 65536.0);
    const auto grid = static_cast<std::size_t>(std::ceil((f_hi - f_lo) / e.df)) + 1;
    const auto guard = static_cast<std::size_t>(std::ceil(1.5 / (span * e.df)));
    const std::vector<double> chunk_tau = chunk_times(tau, e.chunk, e.chunk_len);
    e.peak = phase_periodogram(chunk_tau.data(), e.chunk_len, f_lo, e.df, grid, guard);
    // Random phases reach ~sqrt(ln(grid) / n); 4 / sqrt(n) keeps well clear of that.
    coherence_needed = std::min(0.5, 4.0 / std::sqrt(static_cast<double>(e.chunk_len)));
    const bool clear =
        e.peak.second < 0.75 * e.peak.resultant && e.peak.resultant >= coherence_needed;
    if (clear || e.chunk_len >= std::min(n, kMaxChunk)) break;
    e.chunk_len = std::min(n, e.chunk_len * 4);
  }
  if (e.peak.resultant < coherence_needed) {
    throw std::invalid_argument(kNotUniform + "no dominant period (phase coherence " +
                                to_string_g(e.peak.resultant) + " at " +
                                to_string_g(1.0 / e.peak.f_hz) + " s, needed " +
                                to_string_g(coherence_needed) + ")");
  }
  return e;
}

// Slot numbers k for samples [fine_start, fine_start + fine_len): the coarse peak refined on
// that longer chunk around the coarse one (within the coarse peak's bin), then iterated
// least-squares line fit and reassignment (at most 10 rounds). Returns 1 / the refined
// frequency: the period the later stages start from (s).
double assign_fine_chunk(const Times& tau, const PeriodEstimate& coarse, std::size_t fine_start,
                         std::size_t fine_len, std::vector<double>& k) {
  PhasePeak peak;
  {
    const double span = tau[fine_start + fine_len - 1] - tau[fine_start];
    double df_fine = 0.05 / span;
    auto grid = static_cast<std::size_t>(std::ceil(4.0 * coarse.df / df_fine)) + 1;
    if (grid > 4097) {
      grid = 4097;
      df_fine = 4.0 * coarse.df / 4096.0;
    }
    const std::vector<double> fine_tau = chunk_times(tau, fine_start, fine_len);
    peak = phase_periodogram(fine_tau.data(), fine_len, coarse.peak.f_hz - 2.0 * coarse.df, df_fine,
                             grid, 0);
  }
  for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
    k[i] = nearest_integer(peak.f_hz * (tau[i] - tau[fine_start]) - peak.phase_cycles);
  }
  for (int iteration = 0; iteration < 10; ++iteration) {
    const LocalLine line = fit_local(tau, k, fine_start, fine_start + fine_len, 1.0 / peak.f_hz);
    bool changed = false;
    for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
      const double slot = nearest_integer(line.slot(tau[i]));
      changed |= slot != k[i];
      k[i] = slot;
    }
    if (!changed) break;
  }
  return 1.0 / peak.f_hz;
}

// Extend the slots of [fine_start, fine_end) both ways: each block of 256 takes its slots from
// a line fitted to the ~kWindow samples already assigned next to it, so single differences
// never decide and drift is tracked. Collisions are resolved later, by check_pass.
void extend_assignment(const Times& tau, std::size_t n, std::size_t fine_start,
                       std::size_t fine_end, double period0, std::vector<double>& k) {
  constexpr std::size_t kExtendBlock = 256;
  for (std::size_t j = fine_end; j < n;) {
    const std::size_t lo = j - std::min(j - fine_start, kWindow);
    const LocalLine line = fit_local(tau, k, lo, j, period0);
    const std::size_t end = std::min(n, j + kExtendBlock);
    for (; j < end; ++j) k[j] = nearest_integer(line.slot(tau[j]));
  }
  for (std::size_t j = fine_start; j > 0;) {
    const std::size_t hi = j + std::min(n - j, kWindow);
    const LocalLine line = fit_local(tau, k, j, hi, period0);
    const std::size_t end = j > kExtendBlock ? j - kExtendBlock : 0;
    while (j > end) {
      --j;
      k[j] = nearest_integer(line.slot(tau[j]));
    }
  }
}

// What a checking pass over all samples finds.
struct CheckStats {
  std::size_t ambiguous = 0;   // samples moved out of a shared slot or > 0.45 period off
  std::size_t collisions = 0;  // shared slots that could not be resolved
  std::size_t first_collision = 0;
  double worst = 0.0;  // largest |residual - center_s| / period
};

// One pass: every sample against a line centred on its block of 512 (two-sided, so better than
// the extrapolation that assigned it, and good with longer blocks), reassigning in place. Two
// samples in one slot (one of them about half a period off, e.g. a rare long arrival delay)
// are resolved by the neighbours: whichever moves to the free adjacent slot with the smaller
// residual moves, and counts as ambiguous. `center_s` is the residual at the middle of the
// rounding window. Appends every stride-th residual to `residuals`; true if any slot changed.
bool check_pass(const Times& tau, std::size_t n, double period0, double center_s,
                std::size_t stride, std::vector<double>& k, CheckStats& stats,
                std::vector<double>& residuals) {
  constexpr std::size_t kCheckBlock = 512;
  bool changed = false;
  double previous_old = 0.0;  // k[i - 1] before this pass touched it
  for (std::size_t b = 0; b < n; b += kCheckBlock) {
    const std::size_t e = std::min(n, b + kCheckBlock);
    // A window of kWindow samples centred on the block, shifted inwards at the ends.
    const std::size_t mid = (b + e) / 2;
    std::size_t lo = mid > kWindow / 2 ? mid - kWindow / 2 : 0;
    const std::size_t hi = std::min(n, lo + kWindow);
    lo = hi > kWindow ? std::min(lo, hi - kWindow) : 0;
    const LocalLine line = fit_local(tau, k, lo, hi, period0);
    for (std::size_t i = b; i < e; ++i) {
      const double old = k[i];
      double slot = nearest_integer(line.slot(tau[i] - center_s));
      if (i > 0 && slot <= k[i - 1]) [[unlikely]] {
        const double up = std::abs(line.residual(tau[i], k[i - 1] + 1.0) - center_s);
        const bool can_move_down = i < 2 || slot - 1.0 > k[i - 2];
        const double down =
            can_move_down ? std::abs(line.residual(tau[i - 1], slot - 1.0) - center_s) : kInf;
        if (std::min(up, down) > 0.75 * line.period) {
          if (stats.collisions++ == 0) stats.first_collision = i;
        } else if (down < up) {
          changed |= slot - 1.0 != previous_old;
          k[i - 1] = slot - 1.0;
        } else {
          slot = k[i - 1] + 1.0;
        }
        ++stats.ambiguous;
      }
      changed |= slot != old;
      k[i] = slot;
      previous_old = old;
      const double residual = line.residual(tau[i], slot);
      const double periods = std::abs(residual - center_s) * line.inv_period;
      stats.worst = std::max(stats.worst, periods);
      stats.ambiguous += periods > 0.45 ? 1 : 0;
      if (i % stride == 0) residuals.push_back(residual);
    }
  }
  return changed;
}

// check_pass until a pass changes nothing (at most 4); that pass's statistics, and its
// residuals in `residuals`. After the first pass the rounding window is centred on the middle
// of the arrival spread (midpoint of its 0.1% and 99.9% quantiles) rather than on the mean:
// the same for symmetric jitter, but one-sided delays (mostly short, rarely long) then may
// reach nearly a period instead of half a period minus their mean.
CheckStats check_slots(const Times& tau, std::size_t n, double period0, std::vector<double>& k,
                       std::vector<double>& residuals) {
  CheckStats stats;
  const std::size_t jitter_stride = stride_for(n, clock_detail::kSubsample);
  double center_s = 0.0;  // residual at the middle of the rounding window
  for (int pass = 0; pass < 4; ++pass) {
    stats = CheckStats{};
    residuals.clear();
    bool changed = check_pass(tau, n, period0, center_s, jitter_stride, k, stats, residuals);
    if (pass == 0 && !residuals.empty()) {
      std::vector<double> sorted = residuals;
      const auto tail = static_cast<std::ptrdiff_t>(sorted.size() / 1000);
      std::nth_element(sorted.begin(), sorted.begin() + tail, sorted.end());
      const double low = sorted[static_cast<std::size_t>(tail)];
      std::nth_element(sorted.begin(), sorted.end() - 1 - tail, sorted.end());
      const double high = *(sorted.end() - 1 - tail);
      center_s = 0.5 * (low + high);
      changed |= std::abs(center_s) > 0.02 * period0;
    }
    if (!changed) break;
  }
  return stats;
}

// Throws unless slots strictly increase and the checks' collisions are none.
void reject_collisions(const std::vector<double>& k, std::size_t n, double period0,
                       CheckStats stats) {
  for (std::size_t i = 1; i < n && stats.collisions == 0; ++i) {
    if (k[i] <= k[i - 1]) {
      stats.collisions = 1;
      stats.first_collision = i;
    }
  }
  if (stats.collisions > 0) {
    throw std::invalid_argument(
        kNotUniform + "samples " + std::to_string(stats.first_collision - 1) + " and " +
        std::to_string(stats.first_collision) + " fall into the same slot of period " +
        to_string_g(period0) + " s (" + std::to_string(stats.collisions) + " such collisions)");
  }
}

// Sustained skipping (as opposed to a few dropouts, however long): throws if within any
// kWindow consecutive samples the share of steps that skip slots exceeds max_local_skip_fraction.
void reject_sustained_skipping(const std::vector<double>& k, std::size_t n, double period_s,
                               const InferIndexOptions& options) {
  std::size_t skipping = 0;
  for (std::size_t i = 1; i < n; ++i) {
    skipping += k[i] - k[i - 1] > 1.0 ? 1 : 0;
    if (i > kWindow) skipping -= k[i - kWindow] - k[i - kWindow - 1] > 1.0 ? 1 : 0;
    const std::size_t steps = std::min(i, kWindow);
    if (steps >= std::min(n - 1, kWindow) &&
        static_cast<double>(skipping) >
            options.max_local_skip_fraction * static_cast<double>(steps)) [[unlikely]] {
      throw std::invalid_argument(
          kNotUniform + std::to_string(skipping) + " of the " + std::to_string(steps) +
          " steps before sample " + std::to_string(i) + " skip slots of period " +
          to_string_g(period_s) + " s; the rate changes or the stream is irregular");
    }
  }
}

// Fills period_s, worst_residual_periods, n_lost, n_gaps and jitter_s of `out` from its slots
// (out.index, shifted here to start at 0) and the final check, throwing where the stream is not
// uniform: collisions, too many ambiguous samples, too many empty slots, sustained skipping.
void finish_result(const Times& tau, std::size_t n, double period0, const CheckStats& stats,
                   const std::vector<double>& residuals, const InferIndexOptions& options,
                   InferredIndex& out) {
  std::vector<double>& k = out.index;
  reject_collisions(k, n, period0, stats);
  const LocalLine global = fit_local(tau, k, 0, n, period0);
  out.period_s = global.period;
  out.worst_residual_periods = stats.worst;
  if (static_cast<double>(stats.ambiguous) >
      options.max_ambiguous_fraction * static_cast<double>(n)) {
    throw std::invalid_argument(
        kNotUniform + std::to_string(stats.ambiguous) + " of " + std::to_string(n) +
        " samples lie between slots (more than 0.45 period of " + to_string_g(global.period) +
        " s off the clock line; allowed fraction " + to_string_g(options.max_ambiguous_fraction) +
        ")");
  }
  const double slots = k[n - 1] - k[0] + 1.0;
  out.n_lost = static_cast<std::size_t>(slots) - n;
  if (static_cast<double>(out.n_lost) > options.max_lost_fraction * slots) {
    throw std::invalid_argument(kNotUniform + "period " + to_string_g(global.period) +
                                " s would leave " + std::to_string(out.n_lost) + " of " +
                                to_string_g(slots) +
                                " slots empty; the stream is slower or irregular");
  }
  // Steps that skip slots are at most n_lost: when even all of them in one window could not
  // exceed the allowed share, the window check cannot fail (and with none lost there are no gaps
  // to count).
  if (static_cast<double>(out.n_lost) >
      options.max_local_skip_fraction * static_cast<double>(std::min(n - 1, kWindow)))
    reject_sustained_skipping(k, n, global.period, options);
  if (out.n_lost > 0) {
    for (std::size_t i = 1; i < n; ++i) out.n_gaps += k[i] - k[i - 1] > 1.0 ? 1 : 0;
  }
  const double k_first = k[0];
  if (k_first != 0.0) {
    for (std::size_t i = 0; i < n; ++i) k[i] -= k_first;
  }
  out.jitter_s = residuals.empty() ? 0.0 : mad_sigma(residuals, median(residuals));
}

}  // namespace

InferredIndex infer_sample_indices(std::span<const double> t_s, const InferIndexOptions& options) {
  check_times(t_s);
  const std::size_t n = t_s.size();
  const Times tau{t_s.data(), t_s[0]};
  std::vector<double> buffer;
  const PeriodEstimate coarse = coarse_period(tau, n, buffer);

  // Refine on a longer chunk around the first one. The slot numbers live in the output vector
  // (the only per-sample storage) and are shifted to start at 0 at the end.
  const std::size_t chunk = coarse.chunk, chunk_len = coarse.chunk_len;
  const std::size_t fine_len = std::min<std::size_t>(n, std::max<std::size_t>(chunk_len, 2048));
  const std::size_t fine_start =
      std::min(n - fine_len, chunk > (fine_len - chunk_len) / 2 ? chunk - (fine_len - chunk_len) / 2
                                                                : std::size_t{0});
  InferredIndex out;
  std::vector<double>& k = out.index;
  k.assign(n, 0.0);
  const double period0 = assign_fine_chunk(tau, coarse, fine_start, fine_len, k);
  extend_assignment(tau, n, fine_start, fine_start + fine_len, period0, k);

  const CheckStats stats = check_slots(tau, n, period0, k, buffer);
  finish_result(tau, n, period0, stats, buffer, options, out);
  return out;
}

}  // namespace sweepbench::dsp
