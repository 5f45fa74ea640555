// systemd service notifications (libsystemd sd_notify): READY after the bench self-check,
// STATUS lines for `systemctl status`, WATCHDOG keep-alives from the main loop, STOPPING on
// SIGTERM. Outside systemd (no NOTIFY_SOCKET) every call is a no-op returning false.
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace sweepbench::daemon {

bool notify_ready(const std::string& status);
bool notify_status(const std::string& status);
bool notify_watchdog();
bool notify_stopping(const std::string& status);
// WatchdogSec of the unit (WATCHDOG_USEC for this pid), if the watchdog is enabled.
std::optional<std::chrono::microseconds> watchdog_interval();

}  // namespace sweepbench::daemon
