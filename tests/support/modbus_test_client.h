// An independent libmodbus TCP client of benchsim's table, for tests that check what the table
// really did (shared by tests/sim and tests/drivers; header-only until tests/support/*.cpp is
// compiled into the test executables).
#pragma once

#include <errno.h>
#include <modbus/modbus.h>

#include <chrono>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>

#include "drivers/register_map.h"

namespace sweepbench::sim::testing {

class ModbusClient {
 public:
  explicit ModbusClient(const nlohmann::json& ep) : map_(drivers::RegisterMap::generic()) {
    ctx_ = modbus_new_tcp(ep.at("modbus_tcp").at("host").get<std::string>().c_str(),
                          ep.at("modbus_tcp").at("port").get<int>());
    modbus_set_slave(ctx_, 1);
    modbus_set_response_timeout(ctx_, 2, 0);
    if (modbus_connect(ctx_) != 0) throw std::runtime_error("modbus connect failed");
  }
  ~ModbusClient() {
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
  modbus_t* ctx() { return ctx_; }
  double input(std::string_view name) {
    const auto& p = map_.at(name);
    std::uint16_t regs[2] = {0, 0};
    if (modbus_read_input_registers(ctx_, p.address, static_cast<int>(p.words()), regs) < 0)
      throw std::runtime_error(std::string("read ") + std::string(name) + ": " +
                               modbus_strerror(errno));
    return drivers::decode(p, regs);
  }
  void write(std::string_view name, double value) {
    const auto& p = map_.at(name);
    const auto regs = drivers::encode(p, value);
    if (modbus_write_registers(ctx_, p.address, static_cast<int>(regs.size()), regs.data()) < 0)
      throw std::runtime_error(std::string("write ") + std::string(name) + ": " +
                               modbus_strerror(errno));
  }
  void sweep_parameters(double f0, double f1, double duration, double amplitude, int unit) {
    write(drivers::table_points::sweep_mode, 0);
    write(drivers::table_points::amplitude_unit, unit);
    write(drivers::table_points::f_start_hz, f0);
    write(drivers::table_points::f_end_hz, f1);
    write(drivers::table_points::duration_s, duration);
    write(drivers::table_points::amplitude, amplitude);
    write(drivers::table_points::preroll_s, 0.2);
    write(drivers::table_points::postroll_s, 0.2);
  }
  // Polls state until it equals `want` (or ~timeout), returning the last state read.
  int wait_state(int want, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    int s = -1;
    while (std::chrono::steady_clock::now() < end) {
      s = static_cast<int>(input(drivers::table_points::state));
      if (s == want) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return s;
  }

 private:
  modbus_t* ctx_;
  drivers::RegisterMap map_;
};

}  // namespace sweepbench::sim::testing
