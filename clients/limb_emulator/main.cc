// cosafe-limb-emulator: the soft limb and its firmware behind a pty, for
// running the limb gateway without hardware (limb_emulator.h):
//   cosafe-limb-emulator --link /tmp/cosafe-limb0 &
//   cosafe-limb-gateway --serial /tmp/cosafe-limb0 ...
// Prints the pty and the link, then a status line every few seconds; exits
// 0 on SIGINT/SIGTERM or after --duration-s.
#include <signal.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>

#include "CLI/CLI.hpp"
#include "clients/limb_emulator/limb_emulator.h"

namespace {

std::atomic<bool> g_stop{false};

void OnSignal(int) { g_stop.store(true); }

}  // namespace

int main(int argc, char** argv) {
  cosafe::limb::LimbEmulatorOptions options;
  options.link_path = "/tmp/cosafe-limb0";
  bool no_hardware_like = false;
  double duration_s = 0.0;
  double status_every_s = 5.0;
  std::string log_path;
  int sensor_period_ms = options.sensor_period_ms;

  CLI::App app{"Soft-limb firmware emulator on a pseudo-terminal (thesis §3.7)"};
  app.add_option("--link", options.link_path, "stable symlink to the pty slave ('' = none)")
      ->capture_default_str();
  app.add_option("--hardware-seed", options.hardware_seed,
                 "seed of the hardware-like parameter perturbation")
      ->capture_default_str();
  app.add_flag("--no-hardware-like", no_hardware_like, "nominal simulator parameters, no noise");
  app.add_option("--sensor-period-ms", sensor_period_ms, "SENSOR period (one tick), ms")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  app.add_option("--reset-seed", options.reset_seed, "seed of the start state and sensor noise")
      ->capture_default_str();
  app.add_option("--duration-s", duration_s, "run time in s (0 = until SIGINT/SIGTERM)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--status-every-s", status_every_s, "status line period, s")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--log-duties", log_path,
                 "CSV of every tick: wall_ms (Unix ms), true theta_x, theta_y (deg), "
                 "applied duties up, down, left, right (permille)");
  CLI11_PARSE(app, argc, argv);
  options.hardware_like = !no_hardware_like;
  options.sensor_period_ms = static_cast<uint16_t>(sensor_period_ms);
  if (options.status_period_ms % options.sensor_period_ms != 0 ||
      options.status_period_ms < options.sensor_period_ms) {
    options.status_period_ms = options.sensor_period_ms * ((100 + sensor_period_ms - 1) / sensor_period_ms);
  }

  auto emulator = cosafe::limb::LimbEmulator::Create(options);
  if (!emulator.ok()) {
    std::fprintf(stderr, "cosafe-limb-emulator: %s\n", emulator.status().ToString().c_str());
    return 2;
  }
  std::ofstream log;
  if (!log_path.empty()) {
    log.open(log_path);
    if (!log) {
      std::fprintf(stderr, "cosafe-limb-emulator: cannot write --log-duties %s\n", log_path.c_str());
      return 2;
    }
    log << "wall_ms,theta_x,theta_y,duty_up,duty_down,duty_left,duty_right\n";
    (*emulator)->SetTickObserver([&log](const cosafe::limb::LimbEmulatorTick& tick) {
      const auto wall_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                               std::chrono::system_clock::now().time_since_epoch())
                               .count();
      char line[160];
      std::snprintf(line, sizeof line, "%lld,%.4f,%.4f,%u,%u,%u,%u\n",
                    static_cast<long long>(wall_ms), tick.theta_deg[0], tick.theta_deg[1],
                    tick.applied[0], tick.applied[1], tick.applied[2], tick.applied[3]);
      log << line;
    });
  }

  struct sigaction action = {};
  action.sa_handler = OnSignal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
  signal(SIGPIPE, SIG_IGN);

  if (absl::Status s = (*emulator)->Start(); !s.ok()) {
    std::fprintf(stderr, "cosafe-limb-emulator: %s\n", s.ToString().c_str());
    return 2;
  }
  std::printf("cosafe-limb-emulator: pty %s link %s (sensor %u ms, status %u ms, %s, seed %llu)\n",
              (*emulator)->pty_path().c_str(),
              options.link_path.empty() ? "(none)" : options.link_path.c_str(),
              options.sensor_period_ms, options.status_period_ms,
              options.hardware_like ? "hardware-like" : "nominal",
              static_cast<unsigned long long>(options.hardware_seed));
  std::fflush(stdout);

  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  Clock::time_point next_status = start + std::chrono::duration_cast<Clock::duration>(
                                              std::chrono::duration<double>(status_every_s));
  while (!g_stop.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const Clock::time_point now = Clock::now();
    if (duration_s > 0 && now - start >= std::chrono::duration<double>(duration_s)) break;
    if (now >= next_status) {
      next_status += std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(status_every_s));
      const cosafe::limb::LimbEmulatorSnapshot s = (*emulator)->Snapshot();
      std::printf(
          "t=%.1fs host=%s |theta|=%.1f deg (%.1f, %.1f) duty=[%u %u %u %u] "
          "rx ok=%llu rej=%llu cmd=%llu tx sensor=%llu status=%llu dropped=%llu late=%llu\n",
          std::chrono::duration<double>(now - start).count(),
          s.host_connected ? "yes" : "no", s.theta_norm_deg, s.true_state[0], s.true_state[1],
          s.applied[0], s.applied[1], s.applied[2], s.applied[3],
          static_cast<unsigned long long>(s.counters.frames_ok),
          static_cast<unsigned long long>(s.counters.frames_rejected),
          static_cast<unsigned long long>(s.counters.commands),
          static_cast<unsigned long long>(s.counters.sensor_frames),
          static_cast<unsigned long long>(s.counters.status_frames),
          static_cast<unsigned long long>(s.counters.tx_dropped),
          static_cast<unsigned long long>(s.counters.late_ticks));
      std::fflush(stdout);
    }
  }
  (*emulator)->Stop();
  if (log.is_open()) log.flush();
  std::printf("cosafe-limb-emulator: stopped\n");
  return 0;
}
