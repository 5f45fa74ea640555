#include "daemon/sd_notify.h"

#include <systemd/sd-daemon.h>

namespace sweepbench::daemon {

namespace {

// unset_environment = 0: the variables stay for later notifications from the same process.
bool send(const std::string& text) {
  return sd_notify(0, text.c_str()) > 0;
}

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n') c = ' ';
  return s;
}

}  // namespace

bool notify_ready(const std::string& status) {
  return send("READY=1\nSTATUS=" + one_line(status));
}
bool notify_status(const std::string& status) {
  return send("STATUS=" + one_line(status));
}
bool notify_watchdog() {
  return send("WATCHDOG=1");
}
bool notify_stopping(const std::string& status) {
  return send("STOPPING=1\nSTATUS=" + one_line(status));
}

std::optional<std::chrono::microseconds> watchdog_interval() {
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) return std::chrono::microseconds(usec);
  return std::nullopt;
}

}  // namespace sweepbench::daemon
