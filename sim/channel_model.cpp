#include "sim/channel_model.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <unsupported/Eigen/MatrixFunctions>

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// A polynomial factor of the transfer function, in s, highest power first, with the angular
// frequency that sets its time scale (used to scale the realisation).
struct Factor {
  std::vector<double> poly_s;
  double scale_rad_s = 1.0;
  int degree() const { return static_cast<int>(poly_s.size()) - 1; }
};

Factor section_factor(const ModelSection& s) {
  const double w = kTwoPi * s.f_hz;
  if (s.order == 1) return {{1.0 / w, 1.0}, std::abs(w)};
  return {{1.0 / (w * w), 2.0 * s.zeta / w, 1.0}, std::abs(w)};
}

// Time scale of a raw polynomial: the geometric mean of its roots' magnitudes.
double poly_scale_rad_s(const std::vector<double>& p) {
  const double lead = p.front();
  const double constant = p.back();
  if (p.size() < 2 || constant == 0.0) return 1.0;
  return std::pow(std::abs(constant / lead), 1.0 / static_cast<double>(p.size() - 1));
}

std::complex<double> eval_poly(const std::vector<double>& p, std::complex<double> s) {
  std::complex<double> acc = 0.0;
  for (double c : p) acc = acc * s + c;
  return acc;
}

std::complex<double> eval_section(const ModelSection& sec, std::complex<double> s) {
  const double w = kTwoPi * sec.f_hz;
  const std::complex<double> q = s / w;
  if (sec.order == 1) return 1.0 + q;
  return q * q + 2.0 * sec.zeta * q + 1.0;
}

std::vector<double> poly_mul(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> out(a.size() + b.size() - 1, 0.0);
  for (std::size_t i = 0; i < a.size(); ++i)
    for (std::size_t j = 0; j < b.size(); ++j) out[i + j] += a[i] * b[j];
  return out;
}

// The factor's polynomial in p = s / w_b (coefficient of s^k times w_b^k).
std::vector<double> in_scaled_variable(const Factor& f, double w_b) {
  std::vector<double> p = f.poly_s;
  const int n = f.degree();
  for (int i = 0; i <= n; ++i) p[i] *= std::pow(w_b, n - i);
  return p;
}

struct Block {
  std::vector<Factor> num;
  std::vector<Factor> den;
};

int degree_of(const std::vector<Factor>& fs) {
  int d = 0;
  for (const auto& f : fs) d += f.degree();
  return d;
}

// Controllable canonical form of one proper block, in its own scaled time w_b*t so that the
// coefficients are O(1) whatever the corner frequencies are.
StateSpace realise_block(const Block& blk) {
  double log_w = 0.0;
  for (const auto& f : blk.den) log_w += std::log(f.scale_rad_s);
  const double w_b = std::exp(log_w / static_cast<double>(blk.den.size()));
  std::vector<double> den{1.0};
  std::vector<double> num{1.0};
  for (const auto& f : blk.den) den = poly_mul(den, in_scaled_variable(f, w_b));
  for (const auto& f : blk.num) num = poly_mul(num, in_scaled_variable(f, w_b));
  const int d = static_cast<int>(den.size()) - 1;
  const double lead = den.front();
  for (double& c : den) c /= lead;
  for (double& c : num) c /= lead;
  num.insert(num.begin(), den.size() - num.size(), 0.0);  // same length as den

  StateSpace ss;
  ss.a = Eigen::MatrixXd::Zero(d, d);
  ss.b = Eigen::VectorXd::Zero(d);
  ss.c = Eigen::RowVectorXd::Zero(d);
  ss.d = num[0];
  for (int i = 0; i + 1 < d; ++i) ss.a(i, i + 1) = 1.0;
  for (int i = 0; i < d; ++i) {
    ss.a(d - 1, i) = -den[d - i];
    ss.c(i) = num[d - i] - ss.d * den[d - i];
  }
  ss.b(d - 1) = 1.0;
  ss.a *= w_b;
  ss.b *= w_b;
  return ss;
}

// y = second(first(u)).
StateSpace series(const StateSpace& first, const StateSpace& second) {
  const int n1 = first.order();
  const int n2 = second.order();
  StateSpace out;
  out.a = Eigen::MatrixXd::Zero(n1 + n2, n1 + n2);
  out.a.topLeftCorner(n1, n1) = first.a;
  out.a.bottomRightCorner(n2, n2) = second.a;
  out.a.bottomLeftCorner(n2, n1) = second.b * first.c;
  out.b.resize(n1 + n2);
  out.b.head(n1) = first.b;
  out.b.tail(n2) = second.b * first.d;
  out.c.resize(n1 + n2);
  out.c.head(n1) = second.d * first.c;
  out.c.tail(n2) = second.c;
  out.d = second.d * first.d;
  return out;
}

void check_section(const ModelSection& s, const std::string& where, bool denominator) {
  if (s.order != 1 && s.order != 2) throw std::invalid_argument(where + ".order must be 1 or 2");
  if (!std::isfinite(s.f_hz) || s.f_hz == 0.0 || (denominator && s.f_hz < 0.0))
    throw std::invalid_argument(where +
                                (denominator ? ".f_hz must be > 0" : ".f_hz must be non-zero"));
  if (s.order == 2 && (!std::isfinite(s.zeta) || (denominator && !(s.zeta > 0.0))))
    throw std::invalid_argument(where +
                                (denominator ? ".zeta must be > 0" : ".zeta must be finite"));
}

void check_poly(std::vector<double>& p, const std::string& where) {
  if (p.empty()) p = {1.0};
  for (double c : p)
    if (!std::isfinite(c)) throw std::invalid_argument(where + ": coefficients must be finite");
  if (p.front() == 0.0)
    throw std::invalid_argument(where + ": leading coefficient must be non-zero");
}

}  // namespace

ContinuousModel::ContinuousModel() : ContinuousModel(1.0, {}, {}, {}, {}, 0.0, "ideal") {}

ContinuousModel::ContinuousModel(double gain, std::vector<ModelSection> numerator,
                                 std::vector<ModelSection> denominator,
                                 std::vector<double> numerator_poly,
                                 std::vector<double> denominator_poly, double delay_s,
                                 std::string name)
    : gain_(gain),
      numerator_(std::move(numerator)),
      denominator_(std::move(denominator)),
      numerator_poly_(std::move(numerator_poly)),
      denominator_poly_(std::move(denominator_poly)),
      delay_s_(delay_s),
      name_(std::move(name)) {
  if (!std::isfinite(gain_) || gain_ == 0.0)
    throw std::invalid_argument("gain must be finite and non-zero");
  if (!std::isfinite(delay_s_) || delay_s_ < 0.0)
    throw std::invalid_argument("delay_s must be >= 0");
  for (std::size_t i = 0; i < numerator_.size(); ++i)
    check_section(numerator_[i], "numerator[" + std::to_string(i) + "]", false);
  for (std::size_t i = 0; i < denominator_.size(); ++i)
    check_section(denominator_[i], "denominator[" + std::to_string(i) + "]", true);
  check_poly(numerator_poly_, "numerator_poly");
  check_poly(denominator_poly_, "denominator_poly");
  realise();
}

ContinuousModel ContinuousModel::preset(std::string_view name) {
  using S = ModelSection;
  if (name == "paper") {
    return ContinuousModel(1.0, {S::second(191.668014, 0.0665098891)},
                           {S::second(204.613800, 0.224972421), S::first(337.916214)}, {}, {}, 0.0,
                           "paper");
  }
  if (name == "ideal") return ContinuousModel(1.0, {}, {}, {}, {}, 0.0, "ideal");
  if (name == "mems")
    return ContinuousModel(1.0, {}, {S::second(300.0, 0.6)}, {}, {}, 1.0e-3, "mems");
  if (name == "wideband")
    return ContinuousModel(1.0, {}, {S::second(1500.0, 0.7)}, {}, {}, 0.0, "wideband");
  if (name == "isolator") {
    // Damping ratio of the zeros / of the poles = sqrt(2): +3.01 dB at the isolator resonance.
    return ContinuousModel(
        1.0, {S::second(191.668014, 0.0665098891), S::second(60.0, 0.05 * std::numbers::sqrt2)},
        {S::second(204.613800, 0.224972421), S::first(337.916214), S::second(60.0, 0.05)}, {}, {},
        0.0, "isolator");
  }
  std::string known;
  for (const auto& n : preset_names()) known += (known.empty() ? "" : ", ") + n;
  throw std::invalid_argument("unknown model preset \"" + std::string(name) +
                              "\" (known: " + known + ")");
}

std::vector<std::string> ContinuousModel::preset_names() {
  return {"paper", "ideal", "mems", "wideband", "isolator"};
}

std::complex<double> ContinuousModel::rational_response(double f_hz) const {
  const std::complex<double> s(0.0, kTwoPi * f_hz);
  std::complex<double> num = gain_ * eval_poly(numerator_poly_, s);
  std::complex<double> den = eval_poly(denominator_poly_, s);
  for (const auto& sec : numerator_) num *= eval_section(sec, s);
  for (const auto& sec : denominator_) den *= eval_section(sec, s);
  return num / den;
}

std::complex<double> ContinuousModel::response(double f_hz) const {
  return rational_response(f_hz) * std::polar(1.0, -kTwoPi * f_hz * delay_s_);
}

void ContinuousModel::realise() {
  double constant_gain = gain_;
  std::vector<Factor> nums;
  std::vector<Factor> dens;
  for (const auto& s : numerator_) nums.push_back(section_factor(s));
  for (const auto& s : denominator_) dens.push_back(section_factor(s));
  if (numerator_poly_.size() > 1)
    nums.push_back({numerator_poly_, poly_scale_rad_s(numerator_poly_)});
  else if (!numerator_poly_.empty())
    constant_gain *= numerator_poly_.front();
  if (denominator_poly_.size() > 1)
    dens.push_back({denominator_poly_, poly_scale_rad_s(denominator_poly_)});
  else if (!denominator_poly_.empty())
    constant_gain /= denominator_poly_.front();

  const int num_degree = degree_of(nums);
  const int den_degree = degree_of(dens);
  if (num_degree > den_degree)
    throw std::invalid_argument("model is improper: numerator degree " +
                                std::to_string(num_degree) + " > denominator degree " +
                                std::to_string(den_degree));

  // Pair numerator factors with denominator factors into small proper blocks: each block takes
  // denominator factors until it can hold the largest numerator factor left, then as many
  // numerator factors as fit. Small blocks keep every realisation well scaled.
  std::stable_sort(nums.begin(), nums.end(),
                   [](const Factor& a, const Factor& b) { return a.degree() > b.degree(); });
  std::vector<Block> blocks;
  std::size_t next_den = 0;
  while (next_den < dens.size()) {
    Block blk;
    const int need = nums.empty() ? 1 : nums.front().degree();
    do {
      blk.den.push_back(dens[next_den++]);
    } while (degree_of(blk.den) < need && next_den < dens.size());
    for (auto it = nums.begin(); it != nums.end();) {
      if (degree_of(blk.num) + it->degree() <= degree_of(blk.den)) {
        blk.num.push_back(*it);
        it = nums.erase(it);
      } else {
        ++it;
      }
    }
    blocks.push_back(std::move(blk));
  }
  // Leftover numerator factors (the denominator ran out): merge trailing blocks until proper;
  // the degree check above guarantees this ends.
  if (!nums.empty()) {
    for (auto& f : nums) blocks.back().num.push_back(f);
    while (degree_of(blocks.back().num) > degree_of(blocks.back().den)) {
      Block last = std::move(blocks.back());
      blocks.pop_back();
      for (auto& f : last.num) blocks.back().num.push_back(f);
      for (auto& f : last.den) blocks.back().den.push_back(f);
    }
  }

  StateSpace ss;
  ss.a.resize(0, 0);
  ss.b.resize(0);
  ss.c.resize(0);
  ss.d = 1.0;
  for (const auto& blk : blocks) ss = series(ss, realise_block(blk));
  ss.c *= constant_gain;
  ss.d *= constant_gain;
  ss_ = std::move(ss);

  if (ss_.order() > 0) {
    Eigen::EigenSolver<Eigen::MatrixXd> eig(ss_.a, false);
    for (Eigen::Index i = 0; i < eig.eigenvalues().size(); ++i) {
      const std::complex<double> p = eig.eigenvalues()(i);
      if (!(p.real() < 0.0)) {
        std::ostringstream msg;
        msg << "model is not stable: pole at " << p.real() << (p.imag() < 0 ? " - " : " + ")
            << std::abs(p.imag()) << "j rad/s";
        throw std::invalid_argument(msg.str());
      }
    }
  }
}

std::string ContinuousModel::describe() const {
  std::ostringstream out;
  out.precision(10);
  auto sections = [&out](const std::vector<ModelSection>& ss) {
    out << "[";
    for (std::size_t i = 0; i < ss.size(); ++i) {
      if (i) out << ", ";
      if (ss[i].order == 1)
        out << "1st " << ss[i].f_hz << " Hz";
      else
        out << "2nd " << ss[i].f_hz << " Hz zeta " << ss[i].zeta;
    }
    out << "]";
  };
  auto poly = [&out](const std::vector<double>& p) {
    out << "{";
    for (std::size_t i = 0; i < p.size(); ++i) out << (i ? ", " : "") << p[i];
    out << "}";
  };
  out << name_ << ": gain " << gain_ << ", num ";
  sections(numerator_);
  out << ", den ";
  sections(denominator_);
  if (numerator_poly_.size() > 1 || numerator_poly_.front() != 1.0) {
    out << ", num poly ";
    poly(numerator_poly_);
  }
  if (denominator_poly_.size() > 1 || denominator_poly_.front() != 1.0) {
    out << ", den poly ";
    poly(denominator_poly_);
  }
  out << ", delay " << delay_s_ << " s";
  return out.str();
}

void gauss_legendre(int n, std::vector<double>& nodes, std::vector<double>& weights) {
  if (n < 1) throw std::invalid_argument("gauss_legendre: n must be >= 1");
  nodes.assign(n, 0.0);
  weights.assign(n, 0.0);
  for (int i = 0; i < (n + 1) / 2; ++i) {
    // Newton on P_n from the Chebyshev-like initial guess.
    double x = std::cos(std::numbers::pi * (i + 0.75) / (n + 0.5));
    double dp = 1.0;
    for (int iter = 0; iter < 100; ++iter) {
      double p0 = 1.0;
      double p1 = x;
      for (int k = 2; k <= n; ++k) {
        const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
      }
      dp = n * (x * p1 - p0) / (x * x - 1.0);
      const double dx = p1 / dp;
      x -= dx;
      if (std::abs(dx) < 1e-16) break;
    }
    // Recompute the derivative at the converged root for the weight.
    double p0 = 1.0;
    double p1 = x;
    for (int k = 2; k <= n; ++k) {
      const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
      p0 = p1;
      p1 = p2;
    }
    dp = n * (x * p1 - p0) / (x * x - 1.0);
    nodes[i] = -x;
    nodes[n - 1 - i] = x;
    weights[i] = weights[n - 1 - i] = 2.0 / ((1.0 - x * x) * dp * dp);
  }
}

SampledSystem::SampledSystem(const ContinuousModel& model, double period_s, AnalyticSignal input,
                             int quadrature_nodes)
    : ss_(model.state_space()),
      delay_s_(model.delay_s()),
      period_s_(period_s),
      input_(std::move(input)) {
  if (!(period_s_ > 0.0) || !std::isfinite(period_s_))
    throw std::invalid_argument("sampled system: period_s must be > 0");
  if (!input_.value) throw std::invalid_argument("sampled system: input signal has no value");
  if (!std::isfinite(input_.zero_before_s))
    throw std::invalid_argument("sampled system: input zero_before_s must be finite");
  if (!std::is_sorted(input_.breakpoints_s.begin(), input_.breakpoints_s.end()))
    throw std::invalid_argument("sampled system: input breakpoints must be sorted");
  const int n = ss_.order();
  x_ = Eigen::VectorXd::Zero(n);
  x_next_ = Eigen::VectorXd::Zero(n);
  if (n == 0) return;  // a pure gain (and delay): y = D u(t - delay), nothing to integrate

  ad_ = (ss_.a * period_s_).exp();

  // Quadrature order: the integrand exp(A (T - tau)) B u(t + tau) varies on the time scales of
  // the poles and of the input (at most the Nyquist frequency, pi per step). On [0, 1] in units
  // of a sub-interval, Gauss-Legendre's error is c_n * max|f^(2n)| with
  // c_n = (n!)^4 / ((2n+1) ((2n)!)^3), and |f^(2n)| <~ rho^2n; split the step into m equal
  // sub-intervals (rho / m each) until c_n (rho/m)^(2n) < 1e-13.
  int m = 1;
  int nodes = quadrature_nodes;
  if (nodes <= 0) {
    double spectral_radius = 0.0;
    Eigen::EigenSolver<Eigen::MatrixXd> eig(ss_.a, false);
    for (Eigen::Index i = 0; i < eig.eigenvalues().size(); ++i)
      spectral_radius = std::max(spectral_radius, std::abs(eig.eigenvalues()(i)));
    const double rho = std::numbers::pi + spectral_radius * period_s_;
    bool found = false;
    for (m = 1; m <= 64 && !found; ++m) {
      for (nodes = 2; nodes <= 12; ++nodes) {
        const double log_c = 4.0 * std::lgamma(nodes + 1.0) - std::log(2.0 * nodes + 1.0) -
                             3.0 * std::lgamma(2.0 * nodes + 1.0);
        if (log_c + 2.0 * nodes * std::log(rho / m) < std::log(1e-13)) {
          found = true;
          break;
        }
      }
      if (found) break;
    }
    if (!found) throw std::invalid_argument("sampled system: model too fast for the sample rate");
  }
  gauss_legendre(nodes, gl_nodes_, gl_weights_);
  const double sub_s = period_s_ / m;
  node_gain_.resize(n, static_cast<Eigen::Index>(m) * nodes);
  for (int j = 0; j < m; ++j) {
    for (int i = 0; i < nodes; ++i) {
      const double tau = sub_s * (j + 0.5 * (1.0 + gl_nodes_[i]));
      const double w = 0.5 * sub_s * gl_weights_[i];
      node_offsets_s_.push_back(tau);
      node_gain_.col(j * nodes + i) = w * (ss_.a * (period_s_ - tau)).exp() * ss_.b;
    }
  }
  u_nodes_ = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(node_offsets_s_.size()));
}

void SampledSystem::reset() {
  x_.setZero();
  next_breakpoint_ = 0;
}

void SampledSystem::integrate_piece(double t_start_s, double lo_s, double hi_s,
                                    Eigen::VectorXd& acc) const {
  // As many sub-intervals per piece as a full step uses, so the accuracy bound still holds.
  const int per_step = static_cast<int>(node_offsets_s_.size() / gl_nodes_.size());
  const double sub = (hi_s - lo_s) / per_step;
  for (int j = 0; j < per_step; ++j) {
    const double a = lo_s + j * sub;
    for (std::size_t i = 0; i < gl_nodes_.size(); ++i) {
      const double tau = a + 0.5 * sub * (1.0 + gl_nodes_[i]);
      const double w = 0.5 * sub * gl_weights_[i];
      acc += (w * input_.value(t_start_s + tau)) * ((ss_.a * (period_s_ - tau)).exp() * ss_.b);
    }
  }
}

double SampledSystem::step(double t_s) {
  const double u_start = t_s - delay_s_;  // input time at this sample instant
  const bool needs_u0 = ss_.d != 0.0;
  double y = needs_u0 ? ss_.d * input_.value(u_start) : 0.0;
  if (ss_.order() == 0) return y;
  y += ss_.c.dot(x_);

  // Breakpoints strictly inside this step's input interval split the quadrature.
  const auto& bp = input_.breakpoints_s;
  const double u_end = u_start + period_s_;
  const double tol = 1e-9 * period_s_;
  while (next_breakpoint_ < bp.size() && bp[next_breakpoint_] <= u_start + tol) ++next_breakpoint_;
  if (next_breakpoint_ < bp.size() && bp[next_breakpoint_] < u_end - tol) {
    x_next_.noalias() = ad_ * x_;
    double lo = 0.0;
    while (next_breakpoint_ < bp.size() && bp[next_breakpoint_] < u_end - tol) {
      const double hi = bp[next_breakpoint_] - u_start;
      integrate_piece(u_start, lo, hi, x_next_);
      lo = hi;
      ++next_breakpoint_;
    }
    integrate_piece(u_start, lo, period_s_, x_next_);
  } else {
    for (Eigen::Index i = 0; i < u_nodes_.size(); ++i)
      u_nodes_(i) = input_.value(u_start + node_offsets_s_[i]);
    x_next_.noalias() = ad_ * x_;
    x_next_.noalias() += node_gain_ * u_nodes_;
  }
  x_.swap(x_next_);
  return y;
}

}  // namespace sweepbench::sim
