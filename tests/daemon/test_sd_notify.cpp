// sd_notify from the daemon's main loop must never block it: the main loop also serves the
// control socket (an operator's abort). libsystemd's sd_notify() blocks when the manager does
// not read its datagram socket; ours queue to a sender thread and drop the oldest superseded
// messages when the queue is full.
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>

#include "daemon/service/sd_notify.h"

namespace sweepbench::daemon {
namespace {

TEST(SdNotify, AManagerThatDoesNotReadNeverBlocksTheCaller) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("sb-notify-" + std::to_string(getpid()))).string();
  ::unlink(path.c_str());
  const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(setenv("NOTIFY_SOCKET", path.c_str(), 1), 0);

  // Far more than a unix datagram queue holds (max_dgram_qlen, 512 by default): a blocking
  // sender would stop after a few hundred and never return.
  // Detached, so that a caller that does block fails the test instead of hanging it.
  static std::atomic<int> queued{0};
  static std::atomic<bool> done{false};
  std::thread([] {
    for (int i = 0; i < 5000; ++i) queued += notify_status("status " + std::to_string(i)) ? 1 : 0;
    done = true;
  }).detach();
  // A bound, not a deadline: a blocked caller would never finish.
  for (int i = 0; i < 3000 && !done; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_TRUE(done) << "notify_status() blocked on a manager that does not read";
  EXPECT_EQ(queued.load(), 5000);
  EXPECT_GT(notify_dropped(), 0u) << "the queue is bounded";
  EXPECT_FALSE(notify_flush(std::chrono::milliseconds(200))) << "the sender is still blocked";

  // Once the manager reads again, messages flow.
  char buf[256];
  int received = 0;
  for (int i = 0; i < 2000; ++i) {
    const ssize_t n = recv(fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) ++received;
    if (n < 0) {
      if (notify_flush(std::chrono::milliseconds(50))) break;
    }
  }
  EXPECT_GT(received, 0);
  EXPECT_TRUE(notify_flush(std::chrono::seconds(10)));
  unsetenv("NOTIFY_SOCKET");
  close(fd);
  ::unlink(path.c_str());
}

TEST(SdNotify, WithoutANotifySocketEveryCallIsANoOp) {
  unsetenv("NOTIFY_SOCKET");
  EXPECT_FALSE(notify_status("x"));
  EXPECT_FALSE(notify_watchdog());
}

}  // namespace
}  // namespace sweepbench::daemon
