// Every thread of the system, declared once (CONVENTIONS.md, after PX4's work-queue table).
//
// A thread is named by a ThreadId, never by a string: a misspelt thread fails to compile, and its
// name, scheduling policy, priority and CPU live here, not at its start site. Every thread the
// project starts calls apply_thread_spec(ThreadId) first thing. docs/architecture.md "Threads" is
// this table in prose (tests/drivers/test_thread_table.cpp checks that it matches).
//
// A pure header (only libc's pthread and sched): benchsim, which links the wire layer and not the
// drivers, uses the same table for its own threads.
#pragma once

#include <pthread.h>
#include <sched.h>

#include <array>
#include <cstddef>
#include <cstring>
#include <string>
#include <string_view>

namespace sweepbench::drivers {

enum class SchedPolicy { other, fifo };  // SCHED_OTHER (normal) or SCHED_FIFO

constexpr const char* to_string(SchedPolicy policy) {
  return policy == SchedPolicy::fifo ? "SCHED_FIFO" : "SCHED_OTHER";
}

// Order = the order of kThreadTable (static_assert below).
enum class ThreadId : std::size_t {
  // sweepbenchd (and `sweepbench capture`, which runs the same drivers and recorder)
  gpio_events,
  imu_serial,
  imu_can,
  adc_iio,
  table_modbus,
  recorder,
  analysis,
  unit_analysis,
  control,
  sd_notify,
  results_outbox,
  daemon_main,
  // benchsim
  sim_gpio,
  sim_imu,
  sim_iio,
  sim_table,
  sim_main,
};

struct ThreadSpec {
  ThreadId id;
  const char* name;  // the kernel's thread name (ps -L, top -H): at most 15 characters
  SchedPolicy policy;
  int priority;         // SCHED_FIFO priority 1..99; 0 with SchedPolicy::other
  int cpu;              // the CPU it is pinned to, or -1 for any
  const char* owner;    // the file and function that start it (and the class it runs)
  const char* purpose;  // what it does, one line (docs/architecture.md "Threads")
};

// Capture threads above the table poll, the table poll above the recorder, the recorder above
// everything else; the e-stop path (gpio_events) highest, because its edge stops the table
// directly from that thread. Threads that do bursty work (analysis) or talk to peers that may
// stall (control socket, systemd) keep normal scheduling so they never starve the capture.
// benchsim's threads keep normal scheduling: the simulator must not take the CPU from the
// daemon it feeds. No thread is pinned today (cpu -1): the development machine has 2 cores.
inline constexpr std::array kThreadTable = {
    ThreadSpec{ThreadId::gpio_events, "gpio-events", SchedPolicy::fifo, 85, -1,
               "drivers/gpio_lines.cpp GpioLines::activate (SimGpio, LibgpiodGpio)",
               "waits for GPIO edges: e-stop (stops the table from this thread), IMU strobe "
               "timestamps"},
    ThreadSpec{ThreadId::imu_serial, "imu-serial", SchedPolicy::fifo, 80, -1,
               "drivers/imu_stream_driver.cpp ImuStreamDriver::activate (ImuSerialDriver)",
               "reads and decodes IMU frames from the serial port into the RateSample ring"},
    ThreadSpec{ThreadId::imu_can, "imu-can", SchedPolicy::fifo, 80, -1,
               "drivers/imu_stream_driver.cpp ImuStreamDriver::activate (ImuCanDriver)",
               "reads and decodes IMU CAN frames into the RateSample ring"},
    ThreadSpec{ThreadId::adc_iio, "adc-iio", SchedPolicy::fifo, 80, -1,
               "drivers/iio_adc_driver.cpp IioAdcDriver::activate",
               "reads IIO scans of the angle-feedback ADC into the AngleSample ring"},
    ThreadSpec{ThreadId::table_modbus, "table-modbus", SchedPolicy::fifo, 70, -1,
               "drivers/table_driver.cpp TableDriver::activate",
               "polls the table's state and heartbeat over Modbus, writes the keep-alive, "
               "reconnects"},
    ThreadSpec{ThreadId::recorder, "recorder", SchedPolicy::fifo, 60, -1,
               "daemon/run/run_controller.cpp RunController::start (steps its RunMachine); "
               "daemon/session/capture.cpp run_capture (on `sweepbench capture`'s main thread)",
               "drives one run: arms the bench session, commands the table, drains the rings to "
               "disk"},
    ThreadSpec{ThreadId::analysis, "analysis", SchedPolicy::other, 0, -1,
               "daemon/run/live_bode.cpp LiveWorker (one per run step)",
               "the live Bode analysis of a run, fed by the recorder through SPSC rings"},
    ThreadSpec{ThreadId::unit_analysis, "unit-analysis", SchedPolicy::other, 0, -1,
               "daemon/analysis/run_units.cpp for_each_in_parallel (the daemon's analysing "
               "state, analyze --run)",
               "analyses the units of a several-unit run in parallel, one unit at a time, "
               "besides the thread that started it"},
    ThreadSpec{ThreadId::control, "control", SchedPolicy::other, 0, -1,
               "daemon/service/control_socket.cpp ControlSocket::start",
               "serves every control-socket client with poll(): requests, replies, events"},
    ThreadSpec{ThreadId::sd_notify, "sd-notify", SchedPolicy::other, 0, -1,
               "daemon/service/sd_notify.cpp Sender::post (started at the first message)",
               "sends the queued sd_notify messages, so a stalled manager never blocks the "
               "main loop"},
    ThreadSpec{ThreadId::results_outbox, "results-outbox", SchedPolicy::other, 0, -1,
               "daemon/results/outbox_sender.cpp OutboxSender::start",
               "delivers the outbox's finished runs to the fleet database, with backoff; a run "
               "never waits for it"},
    ThreadSpec{ThreadId::daemon_main, "sweepbenchd", SchedPolicy::other, 0, -1,
               "daemon/service/sweepbenchd_main.cpp main (the process's own thread)",
               "signals, watchdog and status; not renamed (its name is the process's)"},
    ThreadSpec{ThreadId::sim_gpio, "sim-gpio", SchedPolicy::other, 0, -1,
               "sim/sim_gpio.cpp SimGpio::start",
               "benchsim's GPIO socket: sends e-stop and strobe edges, serves table_enable"},
    ThreadSpec{ThreadId::sim_imu, "sim-imu", SchedPolicy::other, 0, -1,
               "sim/sim_imu_device.cpp SimImuDevice::start",
               "benchsim's IMU: simulates samples and sends them on the pty and/or CAN socket"},
    ThreadSpec{ThreadId::sim_iio, "sim-iio", SchedPolicy::other, 0, -1,
               "sim/sim_iio_device.cpp SimIioDevice::start",
               "benchsim's ADC: writes IIO scans of the table angle into the FIFO"},
    ThreadSpec{ThreadId::sim_table, "sim-table", SchedPolicy::other, 0, -1,
               "sim/sim_table_server.cpp SimTableServer::start",
               "benchsim's table: the Modbus TCP/RTU server, moves the simulated table"},
    ThreadSpec{ThreadId::sim_main, "benchsim", SchedPolicy::other, 0, -1,
               "sim/benchsim_main.cpp run_live (the process's own thread)",
               "waits for SIGTERM/SIGINT and stops the devices; not renamed"},
};

namespace detail {
constexpr bool thread_table_is_consistent() {
  for (std::size_t i = 0; i < kThreadTable.size(); ++i) {
    const ThreadSpec& s = kThreadTable[i];
    const std::string_view name = s.name;
    if (static_cast<std::size_t>(s.id) != i) return false;  // indexed by its ThreadId
    if (name.empty() || name.size() > 15) return false;     // pthread_setname_np's limit
    if ((s.policy == SchedPolicy::fifo) != (s.priority >= 1 && s.priority <= 99)) return false;
    if (s.policy == SchedPolicy::other && s.priority != 0) return false;
    for (std::size_t j = 0; j < i; ++j)
      if (name == std::string_view(kThreadTable[j].name)) return false;
  }
  return true;
}
}  // namespace detail
static_assert(detail::thread_table_is_consistent(),
              "kThreadTable: each entry at its ThreadId's index, a 1-15 character unique name, "
              "FIFO priority 1..99 or normal scheduling with priority 0");
static_assert(kThreadTable.size() == static_cast<std::size_t>(ThreadId::sim_main) + 1,
              "kThreadTable: one entry per ThreadId");

constexpr const ThreadSpec& thread_spec(ThreadId id) {
  return kThreadTable[static_cast<std::size_t>(id)];
}

// Applies the spec to the calling thread: name, SCHED_FIFO priority (or normal scheduling for a
// SCHED_OTHER spec, whatever the creator's), CPU affinity. Where the
// process may not (no CAP_SYS_NICE or RLIMIT_RTPRIO, no such CPU) it keeps normal scheduling and
// returns a warning naming what was not applied ("" when all was applied). Never fails the caller.
inline std::string apply_thread_spec(ThreadId id) {
  const ThreadSpec& spec = thread_spec(id);
  std::string warning;
  char short_name[16] = {};
  std::strncpy(short_name, spec.name, sizeof short_name - 1);
  pthread_setname_np(pthread_self(), short_name);
  if (spec.policy == SchedPolicy::fifo) {
    sched_param param{};
    param.sched_priority = spec.priority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    if (rc != 0)
      warning += std::string("thread ") + spec.name + ": SCHED_FIFO " +
                 std::to_string(spec.priority) + " not applied (" + std::strerror(rc) +
                 "), running with normal scheduling; ";
  } else {
    // A thread inherits its creator's policy: one started from a SCHED_FIFO thread (the
    // recorder starts the live analysis and the unit analyses) goes back to normal scheduling.
    // Lowering one's own policy is always permitted.
    sched_param param{};
    (void)pthread_setschedparam(pthread_self(), SCHED_OTHER, &param);
  }
  if (spec.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(spec.cpu, &set);
    const int rc = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    if (rc != 0)
      warning += std::string("thread ") + spec.name + ": CPU " + std::to_string(spec.cpu) +
                 " affinity not applied (" + std::strerror(rc) + "); ";
  }
  return warning;
}

}  // namespace sweepbench::drivers
