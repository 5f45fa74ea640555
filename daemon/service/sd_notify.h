// systemd service notifications (libsystemd sd_notify): READY after the bench self-check,
// STATUS lines for `systemctl status`, WATCHDOG keep-alives from the main loop, STOPPING on
// SIGTERM. Outside systemd (no NOTIFY_SOCKET) every call is a no-op returning false.
// The calls never block: they queue the message (true = queued) for one sender thread, since
// libsystemd's sd_notify() blocks while the manager does not read its socket.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>

namespace sweepbench::daemon {

bool notify_ready(const std::string& status);
bool notify_status(const std::string& status);
bool notify_watchdog();
bool notify_stopping(const std::string& status);
// Messages dropped because the queue was full (the manager not reading).
std::uint64_t notify_dropped();
// Waits until every queued message has been handed to the socket; false on timeout.
bool notify_flush(std::chrono::milliseconds timeout);
// WatchdogSec of the unit (WATCHDOG_USEC for this pid), if the watchdog is enabled.
std::optional<std::chrono::microseconds> watchdog_interval();

}  // namespace sweepbench::daemon
