#include "daemon/session/imu_sample_source.h"

namespace sweepbench::daemon {

ImuSampleSource::ImuSampleSource(drivers::RateStreamDevice& imu, drivers::GpioLines* gpio,
                                 bool use_strobe, double latency_hint_s)
    : imu_(imu), gpio_(gpio), buf_(4096), edges_(1024) {
  if (gpio_ != nullptr && use_strobe)
    matcher_.emplace(drivers::StrobeMatcherOptions{.latency_hint_s = latency_hint_s});
}

void ImuSampleSource::pull() {
  // Edges first: a sample popped now may need an edge the GPIO thread has already queued.
  if (gpio_ != nullptr) {
    std::size_t n;
    while ((n = gpio_->strobe_edges_ring().pop_bulk(edges_.data(), edges_.size())) > 0) {
      if (!matcher_) continue;  // strobe not used: keep the ring from filling
      for (std::size_t i = 0; i < n; ++i)
        if (edges_[i].asserting) matcher_->add_edge(edges_[i].t_ns);
    }
  }
}

void ImuSampleSource::pop(std::vector<drivers::RateSample>& out) {
  out.clear();
  pull();
  std::size_t n;
  while ((n = imu_.samples().pop_bulk(buf_.data(), buf_.size())) > 0) {
    if (!matcher_) {
      out.insert(out.end(), buf_.begin(), buf_.begin() + static_cast<std::ptrdiff_t>(n));
      continue;
    }
    for (std::size_t i = 0; i < n; ++i) matcher_->add_sample(buf_[i]);
  }
  if (matcher_) matcher_->take(out);
}

void ImuSampleSource::finish(std::vector<drivers::RateSample>& out) {
  pop(out);
  if (!matcher_) return;
  matcher_->finish();
  matcher_->take(out);
}

nlohmann::json ImuSampleSource::counters() const {
  if (!matcher_) return nlohmann::json::object();
  return {{"matched", matcher_->matched()}, {"unmatched", matcher_->unmatched()},
          {"relocks", matcher_->relocks()}, {"late", matcher_->late()},
          {"edges", matcher_->edges()},     {"period_ns", matcher_->period_ns()}};
}

}  // namespace sweepbench::daemon
