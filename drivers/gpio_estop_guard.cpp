#include "drivers/gpio_estop_guard.h"

#include "drivers/monotonic_clock.h"

namespace sweepbench::drivers {

EstopGuard::EstopGuard(GpioLines& gpio, TableDevice& table) : table_(table) {
  gpio.set_estop_callback([this](const GpioEdge& edge) { on_edge(edge); });
}

void EstopGuard::on_edge(const GpioEdge& edge) {
  if (!edge.asserting) return;  // releasing the button does not restart anything
  const std::int64_t entered = monotonic_ns();
  const DeviceStatus s = table_.estop();
  const std::int64_t acked = monotonic_ns();
  delivery_ns_ = entered - edge.t_ns;
  ack_ns_ = acked - edge.t_ns;
  if (!s.ok) {
    ++failures_;
    std::lock_guard lock(error_mutex_);
    last_error_ = s.message;
  }
  ++trips_;
}

std::string EstopGuard::last_error() const {
  std::lock_guard lock(error_mutex_);
  return last_error_;
}

}  // namespace sweepbench::drivers
