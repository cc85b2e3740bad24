// cosafe-limb-fil: the limb firmware in the loop. Runs limb_firmware.elf on
// a simulated ATmega328P at 16 MHz (simavr) in real time, with
//   - USART0 bridged to a pseudo-terminal (--link PATH: a symlink to it), so
//     the limb gateway opens it like the UNO's /dev/ttyACM0;
//   - the TWI bus answered by an emulated Bend Labs two-axis ADS
//     (ads_emulator.h) whose angles come from cosafe::sim::SoftLimb;
//   - the four coil duties read back from the timer/port registers every
//     simulated millisecond (coil_readback.h), averaged over each 20 ms
//     sensor period and applied to SoftLimb for one Step (one Step = one
//     sensor period: decision_period_s = sensor_period_s = 0.02).
// Real time: the simulation runs in 1 ms slices of AVR cycles; before each
// slice the host sleeps until the wall clock (CLOCK_MONOTONIC) has reached
// the slice's start, so simulated time tracks wall time to within a slice
// as long as simavr is faster than 16 MHz (measured: ~5 % of one host core
// for real time; the firmware sleeps in idle mode ~85 % of the time). A host that falls behind catches up
// flat out; the lag is reported on exit. Serial bytes cross between the pty and the simulated UART once per
// slice (<= 1 ms added each way).
// --log-duties FILE writes CSV rows "wall_ms,sim_ms,up,down,left,right"
// (wall_ms = CLOCK_MONOTONIC in ms, comparable with any other process's
// CLOCK_MONOTONIC; duties in permille as read from the pins) on every
// change and every 100 ms. Other options: --hardware-like (SoftLimb's
// perturbed, noisy, delayed variant, parameters from --seed), --sensor-dead
// (the ADS never acknowledges), --sensor-dead-after S (from S simulated
// seconds on), --sensor-bad-data (reads return a non-sample packet),
// --device-id N (EEPROM bytes 0..3, DEVICE_INFO's device id), --verbose
// (simavr's trace on stderr). The MCU starts with MCUSR = PORF, as
// after power-up (simavr leaves it 0).
#include <signal.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "avr_eeprom.h"
#include "avr_extint.h"
#include "avr_uart.h"
#include "clients/limb_firmware/fil/ads_emulator.h"
#include "clients/limb_firmware/fil/coil_readback.h"
#include "clients/limb_firmware/fil/pty_bridge.h"
#include "libs/sim/soft_limb.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "sim_irq.h"

namespace cosafe::limb_fil {
namespace {

constexpr uint32_t kFrequencyHz = 16000000;
constexpr uint64_t kSliceCycles = kFrequencyHz / 1000;  // 1 ms
constexpr int kSlicesPerSensorPeriod = 20;              // 20 ms = one SoftLimb Step
constexpr int kLogEverySlices = 100;

std::atomic<bool> g_stop{false};
int g_log_level = LOG_ERROR;

void OnSignal(int) { g_stop = true; }

void Logger(avr_t* /*avr*/, const int level, const char* format, va_list ap) {
  if (level <= g_log_level) std::vfprintf(stderr, format, ap);
}

struct Options {
  std::string elf;
  std::string link;
  std::string log_duties;
  bool hardware_like = false;
  uint64_t seed = 1;
  bool sensor_dead = false;
  bool sensor_bad_data = false;
  double sensor_dead_after_s = -1.0;  // < 0: never
  int64_t device_id = -1;             // < 0: EEPROM left erased
  bool verbose = false;
};

void Usage() {
  std::fprintf(stderr,
               "usage: cosafe-limb-fil --elf limb_firmware.elf [--link PATH] [--log-duties FILE]\n"
               "       [--hardware-like] [--seed N] [--sensor-dead] [--sensor-dead-after S]\n"
               "       [--sensor-bad-data]\n"
               "       [--device-id N] [--verbose]\n");
}

bool ParseOptions(int argc, char** argv, Options* o) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string* out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    std::string v;
    if (a == "--elf") {
      if (!value(&o->elf)) return false;
    } else if (a == "--link") {
      if (!value(&o->link)) return false;
    } else if (a == "--log-duties") {
      if (!value(&o->log_duties)) return false;
    } else if (a == "--hardware-like") {
      o->hardware_like = true;
    } else if (a == "--seed") {
      if (!value(&v)) return false;
      o->seed = std::strtoull(v.c_str(), nullptr, 10);
    } else if (a == "--sensor-dead") {
      o->sensor_dead = true;
    } else if (a == "--sensor-bad-data") {
      o->sensor_bad_data = true;
    } else if (a == "--sensor-dead-after") {
      if (!value(&v)) return false;
      o->sensor_dead_after_s = std::strtod(v.c_str(), nullptr);
    } else if (a == "--device-id") {
      if (!value(&v)) return false;
      o->device_id = std::strtoll(v.c_str(), nullptr, 0);
    } else if (a == "--verbose") {
      o->verbose = true;
    } else {
      std::fprintf(stderr, "cosafe-limb-fil: unknown argument %s\n", a.c_str());
      return false;
    }
  }
  if (o->elf.empty()) {
    std::fprintf(stderr, "cosafe-limb-fil: --elf is required\n");
    return false;
  }
  return true;
}

double MonotonicMs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

void SleepUntilMs(double target_ms) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(target_ms / 1e3);
  ts.tv_nsec = static_cast<long>((target_ms - static_cast<double>(ts.tv_sec) * 1e3) * 1e6);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR && !g_stop) {
  }
}

// UART 0 <-> pty plumbing through simavr's UART IRQs.
struct UartLink {
  avr_irq_t* input = nullptr;  // raise a byte into the AVR's RX
  bool xon = true;             // the AVR's RX FIFO has room
  std::vector<uint8_t> to_host;
  uint64_t bytes_out = 0;
};

void OnUartOutput(avr_irq_t* /*irq*/, uint32_t value, void* param) {
  auto* link = static_cast<UartLink*>(param);
  link->to_host.push_back(static_cast<uint8_t>(value));
  ++link->bytes_out;
}
void OnUartXon(avr_irq_t*, uint32_t, void* param) { static_cast<UartLink*>(param)->xon = true; }
void OnUartXoff(avr_irq_t*, uint32_t, void* param) { static_cast<UartLink*>(param)->xon = false; }

// Clears the UART's STDIO (print lines on the console) and POLL_SLEEP
// (usleep when the firmware polls an empty RX) flags; avr_uart_init sets
// them, a reset keeps what is set.
void QuietUart(avr_t* avr) {
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~static_cast<uint32_t>(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

// simavr's raw sleep callback usleeps while the AVR sleeps; pacing is ours.
void NoSleep(avr_t* /*avr*/, avr_cycle_count_t /*how_long*/) {}

int Run(const Options& opt) {
  g_log_level = opt.verbose ? LOG_TRACE : LOG_ERROR;
  avr_global_logger_set(&Logger);

  elf_firmware_t fw{};
  if (elf_read_firmware(opt.elf.c_str(), &fw) != 0) {
    std::fprintf(stderr, "cosafe-limb-fil: cannot read firmware %s\n", opt.elf.c_str());
    return 2;
  }
  avr_t* avr = avr_make_mcu_by_name("atmega328p");
  if (avr == nullptr) {
    std::fprintf(stderr, "cosafe-limb-fil: simavr has no atmega328p core\n");
    return 2;
  }
  avr_init(avr);
  avr->log = static_cast<uint8_t>(g_log_level);
  fw.frequency = kFrequencyHz;
  std::snprintf(fw.mmcu, sizeof fw.mmcu, "atmega328p");
  avr_load_firmware(avr, &fw);
  avr->frequency = kFrequencyHz;
  avr->sleep = &NoSleep;
  avr->data[kAddrMcusr] = 1;  // PORF: this is a power-on reset
  // simavr 1.6 polls INT0/INT1 (PD2, PD3) every cycle while they are in
  // "strict" low-level mode, the reset default, even with the interrupts
  // masked: that polling was ~2/3 of the host CPU. The firmware uses
  // neither interrupt, so the polling is switched off.
  avr_extint_set_strict_lvl_trig(avr, 0, 0);
  avr_extint_set_strict_lvl_trig(avr, 1, 0);

  if (opt.device_id >= 0) {
    std::array<uint8_t, 4> id{};
    for (int i = 0; i < 4; ++i) id[static_cast<size_t>(i)] = static_cast<uint8_t>(opt.device_id >> (8 * i));
    avr_eeprom_desc_t desc{};
    desc.ee = id.data();
    desc.offset = 0;
    desc.size = 4;
    avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &desc);
  }

  auto pty = PtyBridge::Open(opt.link);
  if (!pty.ok()) {
    std::fprintf(stderr, "cosafe-limb-fil: %s\n", std::string(pty.status().message()).c_str());
    return 2;
  }

  UartLink uart;
  QuietUart(avr);
  uart.input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), &OnUartOutput,
                          &uart);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), &OnUartXon,
                          &uart);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), &OnUartXoff,
                          &uart);

  AdsEmulator ads;
  ads.Attach(avr);
  ads.set_dead(opt.sensor_dead);
  ads.set_bad_data(opt.sensor_bad_data);

  sim::SoftLimbOptions limb_options;
  limb_options.action_mode = sim::SoftLimbActionMode::kContinuous;
  limb_options.sensor_period_s = 0.02;
  limb_options.decision_period_s = 0.02;
  limb_options.terminate_on_unsafe = false;
  limb_options.max_steps = std::numeric_limits<int>::max();
  limb_options.hardware_like = opt.hardware_like;
  limb_options.hardware_seed = opt.seed;
  auto limb = sim::SoftLimb::Create(limb_options);
  if (!limb.ok()) {
    std::fprintf(stderr, "cosafe-limb-fil: SoftLimb: %s\n", std::string(limb.status().message()).c_str());
    return 2;
  }
  Eigen::VectorXd observation;
  if (auto s = (*limb)->Reset(opt.seed, &observation); !s.ok()) {
    std::fprintf(stderr, "cosafe-limb-fil: SoftLimb reset: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  ads.SetAngles(observation[0], observation[1]);

  std::FILE* log = nullptr;
  if (!opt.log_duties.empty()) {
    log = std::fopen(opt.log_duties.c_str(), "w");
    if (log == nullptr) {
      std::fprintf(stderr, "cosafe-limb-fil: --log-duties %s: %s\n", opt.log_duties.c_str(),
                   std::strerror(errno));
      return 2;
    }
    std::fprintf(log, "wall_ms,sim_ms,up,down,left,right\n");
    std::fflush(log);
  }

  struct sigaction sa {};
  sa.sa_handler = &OnSignal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  std::printf("cosafe-limb-fil: firmware %s on atmega328p @ 16 MHz, pty %s%s%s\n", opt.elf.c_str(),
              (*pty)->slave_name().c_str(), opt.link.empty() ? "" : ", link ", opt.link.c_str());
  std::fflush(stdout);

  std::vector<uint8_t> from_host;
  size_t from_host_pos = 0;
  Eigen::Vector4d duty_sum = Eigen::Vector4d::Zero();
  Eigen::VectorXd action(4);
  sim::StepResult step;
  std::array<int, 4> last_permille = {-1, -1, -1, -1};
  uint64_t slice = 0;
  double max_lag_ms = 0.0;
  uint64_t dropped_to_host = 0;
  uint64_t sleep_cycles = 0;
  bool sensor_killed = false;
  int exit_code = 0;
  const double t0 = MonotonicMs();
  const uint64_t cycle0 = avr->cycle;

  while (!g_stop) {
    const double slice_wall = t0 + static_cast<double>(slice);  // 1 ms per slice
    const double now = MonotonicMs();
    if (slice_wall > now) {
      SleepUntilMs(slice_wall);
    } else {
      max_lag_ms = std::max(max_lag_ms, now - slice_wall);
    }

    // Host -> AVR: bytes as long as the AVR's RX FIFO takes them.
    (*pty)->Read(&from_host);
    while (from_host_pos < from_host.size() && uart.xon) {
      avr_raise_irq(uart.input, from_host[from_host_pos++]);
    }
    if (from_host_pos == from_host.size()) {
      from_host.clear();
      from_host_pos = 0;
    }

    const uint64_t slice_end = cycle0 + (slice + 1) * kSliceCycles;
    while (avr->cycle < slice_end) {
      const bool was_asleep = avr->state == cpu_Sleeping;
      const uint64_t before = avr->cycle;
      const int state = avr_run(avr);
      // A SLEEP instruction and the jump to the next event share one call.
      if (was_asleep || state == cpu_Sleeping) sleep_cycles += avr->cycle - before;
      if (state == cpu_Done || state == cpu_Crashed) {
        std::fprintf(stderr, "cosafe-limb-fil: the AVR stopped (%s) at pc 0x%04x\n",
                     state == cpu_Crashed ? "crashed" : "done", avr->pc);
        g_stop = true;
        exit_code = 1;
        break;
      }
    }

    // AVR -> host.
    if (!uart.to_host.empty()) {
      dropped_to_host += (*pty)->Write(uart.to_host.data(), uart.to_host.size());
      uart.to_host.clear();
    }

    // Coil duties read back from the pins.
    const std::array<double, 4> duty = ReadCoilDuties(avr->data);
    for (int i = 0; i < 4; ++i) duty_sum[i] += duty[static_cast<size_t>(i)];
    const std::array<int, 4> permille = DutiesToPermille(duty);
    ++slice;
    if (log != nullptr && (permille != last_permille || slice % kLogEverySlices == 0)) {
      std::fprintf(log, "%.1f,%llu,%d,%d,%d,%d\n", MonotonicMs(), static_cast<unsigned long long>(slice),
                   permille[0], permille[1], permille[2], permille[3]);
      std::fflush(log);
    }
    last_permille = permille;

    if (slice % kSlicesPerSensorPeriod == 0) {
      action = duty_sum / kSlicesPerSensorPeriod;
      duty_sum.setZero();
      if (auto s = (*limb)->Step(action, &step); !s.ok()) {
        std::fprintf(stderr, "cosafe-limb-fil: SoftLimb step: %s\n", std::string(s.message()).c_str());
        exit_code = 1;
        break;
      }
      ads.SetAngles(step.observation[0], step.observation[1]);
    }
    if (!sensor_killed && opt.sensor_dead_after_s >= 0 &&
        static_cast<double>(slice) >= opt.sensor_dead_after_s * 1e3) {
      ads.set_dead(true);
      sensor_killed = true;
    }
  }

  const double wall_s = (MonotonicMs() - t0) / 1e3;
  const double sim_s = static_cast<double>(avr->cycle - cycle0) / kFrequencyHz;
  std::printf(
      "cosafe-limb-fil: stopped after %.2f s simulated / %.2f s wall, max lag %.1f ms, AVR asleep %.1f %%, "
      "uart out %llu bytes (%llu dropped), sensor reads %llu, writes %llu, nacked %llu\n",
      sim_s, wall_s, max_lag_ms,
      100.0 * static_cast<double>(sleep_cycles) /
          static_cast<double>(std::max<uint64_t>(1, avr->cycle - cycle0)),
      static_cast<unsigned long long>(uart.bytes_out), static_cast<unsigned long long>(dropped_to_host),
      static_cast<unsigned long long>(ads.stats().reads), static_cast<unsigned long long>(ads.stats().writes),
      static_cast<unsigned long long>(ads.stats().nacked));
  std::fflush(stdout);
  if (log != nullptr) std::fclose(log);
  avr_terminate(avr);
  return exit_code;
}

}  // namespace
}  // namespace cosafe::limb_fil

int main(int argc, char** argv) {
  cosafe::limb_fil::Options options;
  if (!cosafe::limb_fil::ParseOptions(argc, argv, &options)) {
    cosafe::limb_fil::Usage();
    return 2;
  }
  return cosafe::limb_fil::Run(options);
}
