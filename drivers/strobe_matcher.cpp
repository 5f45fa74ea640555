#include "drivers/strobe_matcher.h"

#include <algorithm>
#include <cmath>
#include <optional>

namespace sweepbench::drivers {

namespace {
constexpr std::size_t kMaxEdgesUnlocked = 4096;  // edges kept while no sample has locked
constexpr std::size_t kLockWindow = 8;           // samples that show a lock is wrong
}  // namespace

StrobeMatcher::StrobeMatcher(StrobeMatcherOptions options) : options_(options) {
  options_.period_edges = std::max(options_.period_edges, 3);
}

std::int64_t StrobeMatcher::arrival_ns(const RateSample& s) {
  // A time surely after the sample was taken: the kernel's receive stamp, else the end of the
  // read() that delivered it.
  if (s.t_kernel_ns >= 0) return s.t_kernel_ns;
  return s.t_host_after_ns >= 0 ? s.t_host_after_ns : s.t_host_before_ns;
}

void StrobeMatcher::add_edge(std::int64_t t_ns) {
  ++edges_seen_;
  if (period_ns_ > 0.0) {
    number_edge(t_ns);
    return;
  }
  learning_.push_back(t_ns);
  if (learning_.size() < static_cast<std::size_t>(options_.period_edges)) return;
  std::vector<double> d;
  for (std::size_t i = 1; i < learning_.size(); ++i)
    d.push_back(static_cast<double>(learning_[i] - learning_[i - 1]));
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  period_ns_ = d[d.size() / 2];
  if (!(period_ns_ > 0.0)) {  // not a strobe (all edges at one instant): start learning again
    period_ns_ = 0.0;
    learning_.clear();
    return;
  }
  for (const std::int64_t t : learning_) number_edge(t);
  learning_.clear();
}

void StrobeMatcher::number_edge(std::int64_t t_ns) {
  if (edges_.empty()) {
    edges_.push_back({0, t_ns});
    return;
  }
  const Edge& last = edges_.back();
  if (t_ns <= last.t_ns) return;  // out of order or repeated: not a new sample instant
  const double periods = static_cast<double>(t_ns - last.t_ns) / period_ns_;
  const auto step = std::max<std::int64_t>(1, std::llround(periods));
  edges_.push_back({last.index + step, t_ns});
  if (!locked_ && edges_.size() > kMaxEdgesUnlocked) edges_.pop_front();
}

void StrobeMatcher::add_sample(const RateSample& sample) {
  pending_.push_back(sample);
  newest_arrival_ns_ = std::max(newest_arrival_ns_, arrival_ns(sample));
}

const StrobeMatcher::Edge* StrobeMatcher::find(std::int64_t index) const {
  auto it = std::lower_bound(edges_.begin(), edges_.end(), index,
                             [](const Edge& e, std::int64_t i) { return e.index < i; });
  return it != edges_.end() && it->index == index ? &*it : nullptr;
}

void StrobeMatcher::emit_front(std::int64_t t_strobe_ns) {
  RateSample s = pending_.front();
  pending_.pop_front();
  s.t_strobe_ns = t_strobe_ns;
  if (t_strobe_ns >= 0)
    ++matched_;
  else
    ++unmatched_;
  ready_.push_back(s);
}

std::optional<std::int64_t> StrobeMatcher::lock_bound(const RateSample& s) const {
  const auto hint_ns = static_cast<std::int64_t>(options_.latency_hint_s * 1e9);
  const auto max_ns = static_cast<std::int64_t>(options_.max_delay_s * 1e9);
  const std::int64_t target = arrival_ns(s) - hint_ns;
  // Every edge up to the target has been seen once a later one has (edges come in order).
  if (edges_.empty() || edges_.back().t_ns <= target) return std::nullopt;
  auto it = std::upper_bound(edges_.begin(), edges_.end(), target,
                             [](std::int64_t t, const Edge& e) { return t < e.t_ns; });
  if (it == edges_.begin()) return std::nullopt;  // the sample predates every edge seen
  --it;
  if (arrival_ns(s) - it->t_ns > max_ns) return std::nullopt;  // no edge near it (strobe off)
  return it->index - static_cast<std::int64_t>(s.counter);
}

bool StrobeMatcher::try_lock(bool expired) {
  // Each sample j bounds the lock from above: its own edge lies at or before A_j - hint, so it
  // is no later than the latest edge there. The least bound over a few samples is the lock as
  // soon as one of them came within a period of the least latency (a frame that sat in a
  // buffer, or whose own edge came before we listened, only gives a looser bound).
  // The bound is taken over every sample of the hold (hold_s of arrivals), not only the first
  // few: a stream often starts with a backlog (frames queued while the reader was starting)
  // that arrives together, several periods late, and would bound the lock an edge too late.
  if (!expired) return false;
  std::optional<std::int64_t> lock;
  for (const RateSample& s : pending_) {
    if (const auto bound = lock_bound(s)) lock = lock ? std::min(*lock, *bound) : *bound;
  }
  if (!lock) return false;
  lock_ = *lock;
  locked_ = true;
  return true;
}

bool StrobeMatcher::decide_front(bool final) {
  const RateSample& s = pending_.front();
  const std::int64_t a = arrival_ns(s);
  const bool expired = final || static_cast<double>(newest_arrival_ns_ - a) > options_.hold_s * 1e9;
  if (edges_.empty()) {
    if (!expired) return false;
    emit_front(-1);
    return true;
  }
  const auto max_ns = static_cast<std::int64_t>(options_.max_delay_s * 1e9);
  const auto hint_ns = static_cast<std::int64_t>(options_.latency_hint_s * 1e9);
  for (int attempt = 0; attempt < 2; ++attempt) {
    if (!locked_ && !try_lock(expired)) {
      if (!expired) return false;
      emit_front(-1);  // no edge fits it
      return true;
    }
    const std::int64_t want = static_cast<std::int64_t>(s.counter) + lock_;
    if (edges_.back().index < want) {
      if (!expired) return false;
      emit_front(-1);  // its edge never came
      return true;
    }
    last_want_ = want;
    if (const Edge* e = find(want)) {
      const std::int64_t delay = a - e->t_ns;
      // Sooner after its edge than the hint allows: the lock came from samples that were all
      // late (a backlog longer than the hold) and is an edge or more too late. Tighten it.
      if (delay >= 0 && delay < hint_ns) {
        if (const auto bound = lock_bound(s); bound && *bound < lock_) {
          lock_ = *bound;
          ++relocks_;
          --attempt;  // (the lock only ever tightens: this ends)
          continue;
        }
      }
      if (delay >= 0 && delay <= max_ns) {
        emit_front(e->t_ns);
        return true;
      }
      if (delay > max_ns) {
        // Too long before its arrival. A wrong lock (a counter reset) gives the samples after
        // it the same delay, give or take the jitter; a starved reader (a loaded host) hands
        // over a burst that arrives together, so their delays fall by a period per sample.
        // Relock only for the first; otherwise this one simply arrived late.
        if (pending_.size() <= kLockWindow && !expired) return false;
        bool wrong_lock = true;
        std::int64_t lo = delay, hi = delay;
        for (std::size_t j = 1; j < pending_.size() && j <= kLockWindow && wrong_lock; ++j) {
          const Edge* ej = find(static_cast<std::int64_t>(pending_[j].counter) + lock_);
          if (ej == nullptr) break;
          const std::int64_t dj = arrival_ns(pending_[j]) - ej->t_ns;
          lo = std::min(lo, dj);
          hi = std::max(hi, dj);
          wrong_lock = dj > max_ns;
        }
        if (static_cast<double>(hi - lo) > 0.5 * static_cast<double>(kLockWindow) * period_ns_)
          wrong_lock = false;
        if (!wrong_lock) {
          ++late_;
          emit_front(e->t_ns);
          return true;
        }
      }
    } else {
      // No edge of that number: missed (strobe ring full, a glitch, or before we listened) if
      // the number's instant, from the nearest edge, fits the sample's arrival; otherwise the
      // lock is wrong.
      auto next = std::lower_bound(edges_.begin(), edges_.end(), want,
                                   [](const Edge& x, std::int64_t i) { return x.index < i; });
      const Edge& near = next == edges_.begin() ? *next : *(next - 1);
      const double expected_ns =
          static_cast<double>(near.t_ns) + static_cast<double>(want - near.index) * period_ns_;
      const double delay = static_cast<double>(a) - expected_ns;
      if (delay >= -0.5 * period_ns_ && delay <= static_cast<double>(max_ns)) {
        emit_front(-1);
        return true;
      }
    }
    // The edge would follow the sample's arrival, or lie too long before it: wrong lock.
    locked_ = false;
    ++relocks_;
  }
  emit_front(-1);
  return true;
}

void StrobeMatcher::take(std::vector<RateSample>& out) {
  while (!pending_.empty() && decide_front(false)) {
  }
  // Edges older than the oldest sample still undecided can no longer be anyone's.
  if (locked_) {
    const std::int64_t keep_from =
        pending_.empty()
            ? last_want_ + 1
            : std::min(last_want_ + 1, static_cast<std::int64_t>(pending_.front().counter) + lock_);
    while (edges_.size() > 1 && edges_.front().index < keep_from - 2) edges_.pop_front();
  }
  out.insert(out.end(), ready_.begin(), ready_.end());
  ready_.clear();
}

void StrobeMatcher::finish() {
  while (!pending_.empty()) decide_front(true);
}  // take() hands them out

}  // namespace sweepbench::drivers
