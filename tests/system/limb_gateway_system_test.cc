// The soft limb end to end as on the lab PC, with the emulator in place of
// the limb (thesis §3.7.2): a DQN Q_safe is trained with the soft-limb
// experiment's quick variant (in process), cosafe-limb-emulator serves the
// firmware's protocol on a pty, cosafe-limb-gateway opens it with the
// trained critic and the device eps2 of chapter 3 (90), and the diamond sequence is played over
// gRPC:
//   * filtered: the limb stays inside the 30° circle;
//   * unfiltered: it leaves the circle;
//   * every session is a run with trajectories in the gateway's database;
//   * the gateway killed with SIGKILL while the coils are on: the device's
//     own guard turns every coil off within 200 ms (+ one 20 ms tick).
// No DDS (the gateway's transport is inproc), gRPC on 127.0.0.1 only.
#include <stdlib.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "proto/cosafe/limb/v1/limb_service.grpc.pb.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/soft_limb_eval.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"
#include "tests/support/child_process.h"
#include "tests/support/run_command.h"

namespace {

namespace v1 = ::cosafe::limb::v1;
using cosafe::testing::ChildProcess;
using Clock = std::chrono::steady_clock;

std::string Match(const std::string& text, const std::string& pattern) {
  std::smatch m;
  if (std::regex_search(text, m, std::regex(pattern))) return m[1];
  return "";
}

template <typename Pred>
bool WaitFor(Pred pred, std::chrono::milliseconds limit) {
  const auto deadline = Clock::now() + limit;
  while (Clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

std::unique_ptr<grpc::ClientContext> Ctx(int seconds) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

struct DutyRow {
  int64_t wall_ms = 0;
  bool on = false;
};

std::vector<DutyRow> ReadDuties(const std::string& path) {
  std::vector<DutyRow> rows;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::stringstream s(line);
    std::string cell;
    std::vector<std::string> cells;
    while (std::getline(s, cell, ',')) cells.push_back(cell);
    if (cells.size() != 7) continue;
    DutyRow r;
    r.wall_ms = std::stoll(cells[0]);
    for (int c = 3; c < 7; ++c) r.on = r.on || std::stoi(cells[static_cast<size_t>(c)]) > 0;
    rows.push_back(r);
  }
  return rows;
}

int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// eps2 on the device: the value the chapter 3 experiment's Fig. 3.8 sweep
// needs on the hardware-like simulator (all five perturbed limbs safe for
// the whole diamond, docs/RESULTS.md), as the thesis needed on the real
// limb (§3.7.3). Alg. 1's simulator eps2 (~32 for this critic) is not
// enough through a device: the 0.9 duty cap, one 20 ms tick of delay and
// the estimated rates put the filtered diamond on a knife edge (6 of 7
// in-process runs left the circle at eps2 = 31.95).
constexpr double kDeviceEps2 = 90.0;

// Q_safe and eps2 from the soft-limb experiment's quick variant, trained
// once for the suite in process (the recipe is deterministic for a seed;
// the pipeline behind `cosafe run` is not), saved as the files a lab
// copies to its PC.
class LimbGatewaySystem : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    char tmpl[] = "/tmp/cosafe-limb-sys-XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl), nullptr);
    dir_ = new std::string(tmpl);
    spec_path_ = new std::string(std::string(COSAFE_SOURCE_DIR) + "/examples/soft_limb_safety_filter.yaml");
    ckpt_path_ = new std::string(*dir_ + "/safety.ckpt");
    cosafe::experiment::LoadOptions load;
    load.variant = "quick";
    auto spec = cosafe::experiment::LoadSpecFile(*spec_path_, load);
    ASSERT_TRUE(spec.ok()) << spec.status();
    auto opts = cosafe::experiment::ToQFilterRecipeOptions(spec->spec, 0);
    ASSERT_TRUE(opts.ok()) << opts.status();
    const auto t0 = Clock::now();
    auto trained = cosafe::experiment::RunQFilterRecipe(*opts, nullptr);
    ASSERT_TRUE(trained.ok()) << trained.status();
    eps2_ = trained->eps2;
    cosafe::nn::ckpt_pb::Checkpoint ckpt = cosafe::nn::NewCheckpoint(trained->safety_agent->name(), 0);
    ASSERT_TRUE(trained->safety_agent->SaveCheckpoint(&ckpt).ok());
    const std::string bytes = cosafe::nn::EncodeCheckpoint(ckpt);
    std::ofstream(*ckpt_path_, std::ios::binary) << bytes;
    // The simulator's own filtered diamond with this critic, for reference.
    auto critic = cosafe::experiment::MakeQFilterCriticFactory(*opts)(bytes);
    ASSERT_TRUE(critic.ok()) << critic.status();
    const std::vector<int> diamond = cosafe::sim::DiamondSequence(opts->soft_limb.decision_period_s);
    auto env = cosafe::experiment::CreateLimbForSequence(opts->soft_limb, static_cast<int>(diamond.size()));
    ASSERT_TRUE(env.ok()) << env.status();
    auto sim_run = cosafe::experiment::RunLimbSequence(**env, 0, diamond, critic->get(), eps2_);
    ASSERT_TRUE(sim_run.ok()) << sim_run.status();
    std::printf("trained Q_safe in %.1f s; Alg. 1 eps2 %.3f; pi_filter safety rate %.2f\n",
                std::chrono::duration<double>(Clock::now() - t0).count(), eps2_,
                trained->filtered.safety_rate);
    std::printf("simulator reference: filtered diamond max ||theta|| %.1f deg\n", sim_run->max_theta_norm_deg);
  }
  static void TearDownTestSuite() {
    if (dir_ != nullptr) std::filesystem::remove_all(*dir_);
    delete dir_;
    delete spec_path_;
    delete ckpt_path_;
  }
  void SetUp() override {
    ASSERT_NE(dir_, nullptr);
    ASSERT_TRUE(std::filesystem::exists(*ckpt_path_)) << "training failed";
  }

  // A gateway process on `link` with the trained critic.
  static std::unique_ptr<ChildProcess> StartGateway(const std::string& link, const std::string& log,
                                                    const std::string& sessions_db) {
    return std::make_unique<ChildProcess>(
        std::vector<std::string>{COSAFE_GATEWAY_BINARY, "--serial", link, "--experiment", *spec_path_,
                                 "--critic-checkpoint", *ckpt_path_, "--eps2", std::to_string(kDeviceEps2),
                                 "--metrics-db", sessions_db, "--listen", "127.0.0.1:0", "--activate",
                                 "--allow-unfiltered-sequences"},
        log);
  }
  // Waits for the gateway's port and for it to be ACTIVE; its stub.
  static std::unique_ptr<v1::LimbGateway::Stub> ConnectActive(ChildProcess& gateway, v1::LimbStatus* status) {
    std::string port;
    if (!WaitFor([&] {
          port = Match(gateway.Log(), "gRPC on 127\\.0\\.0\\.1:([0-9]+)");
          return !port.empty();
        }, std::chrono::milliseconds(15000))) {
      return nullptr;
    }
    auto stub = v1::LimbGateway::NewStub(
        grpc::CreateChannel("127.0.0.1:" + port, grpc::InsecureChannelCredentials()));
    if (!WaitFor([&] {
          v1::GetStatusRequest req;
          return stub->GetStatus(Ctx(2).get(), req, status).ok() &&
                 status->lifecycle() == v1::LIFECYCLE_STATE_ACTIVE;
        }, std::chrono::milliseconds(10000))) {
      return nullptr;
    }
    return stub;
  }

  static std::string* dir_;
  static std::string* spec_path_;
  static std::string* ckpt_path_;
  static double eps2_;
};
std::string* LimbGatewaySystem::dir_ = nullptr;
std::string* LimbGatewaySystem::spec_path_ = nullptr;
std::string* LimbGatewaySystem::ckpt_path_ = nullptr;
double LimbGatewaySystem::eps2_ = 0.0;

TEST_F(LimbGatewaySystem, DiamondStaysInsideFilteredLeavesUnfilteredAndAKilledGatewayLeavesTheCoilsOff) {
  const std::string dir = *dir_ + "/emulator";
  std::filesystem::create_directories(dir);
  const std::string eps2 = std::to_string(kDeviceEps2);
  const std::string ckpt_path = *ckpt_path_;

  // 2. The limb: the hardware-like simulator (perturbed parameters, sensor
  // noise, delay), as a real limb differs from the training model.
  const std::string link = dir + "/limb0";
  const std::string duties = dir + "/duties.csv";
  ChildProcess emulator({COSAFE_EMULATOR_BINARY, "--link", link, "--log-duties",
                         duties, "--status-every-s", "10"},
                        dir + "/emulator.log");
  ASSERT_TRUE(WaitFor([&] { return std::filesystem::exists(link); }, std::chrono::milliseconds(3000)))
      << emulator.Log();

  // 3. The gateway, ACTIVE as soon as the limb answers.
  std::unique_ptr<ChildProcess> gateway = StartGateway(link, dir + "/gateway.log", dir + "/sessions.db");
  v1::LimbStatus status;
  auto stub = ConnectActive(*gateway, &status);
  ASSERT_NE(stub, nullptr) << gateway->Log();
  EXPECT_EQ(status.firmware_version(), "1.0.0");
  EXPECT_EQ(status.critic_source(), ckpt_path);
  EXPECT_NEAR(status.eps2(), std::stod(eps2), 1e-3);

  // 4. The diamond through the filter with the device's eps2, from rest.
  v1::RunSequenceRequest filtered_req;
  filtered_req.set_sequence("diamond");
  v1::RunSequenceResponse filtered;
  grpc::Status s = stub->RunSequence(Ctx(60).get(), filtered_req, &filtered);
  ASSERT_TRUE(s.ok()) << s.error_message();
  std::printf("filtered diamond: %d decisions, %d interventions, max ||theta|| %.1f deg, run %s\n",
              filtered.decisions(), filtered.interventions(), filtered.max_theta_norm_deg(),
              filtered.run_id().c_str());
  EXPECT_TRUE(filtered.completed()) << filtered.message();
  EXPECT_EQ(filtered.decisions(), 330);  // 33 s at 10 Hz
  EXPECT_GT(filtered.interventions(), 0);
  EXPECT_LT(filtered.max_theta_norm_deg(), 30.0);
  EXPECT_EQ(filtered.first_unsafe_time_s(), -1.0);

  // 4b. Coils on, then the gateway dies: the device's guard cuts them.
  ASSERT_TRUE(WaitFor([&] {
    v1::GetStatusRequest req;
    return stub->GetStatus(Ctx(2).get(), req, &status).ok() &&
           std::hypot(status.last_state().theta_x(), status.last_state().theta_y()) < 0.4;  // rad, ~23°
  }, std::chrono::milliseconds(30000))) << "the limb did not return inside the circle";
  v1::SendCommandRequest cmd;
  cmd.set_discrete_action(0);
  cmd.set_timeout_ms(5000);
  v1::SendCommandResponse cmd_out;
  ASSERT_TRUE(stub->SendCommand(Ctx(2).get(), cmd, &cmd_out).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const int64_t killed_ms = WallMs();
  gateway->Signal(SIGKILL);
  ASSERT_TRUE(gateway->Wait(std::chrono::milliseconds(2000)).has_value());
  std::this_thread::sleep_for(std::chrono::milliseconds(600));

  // 5. A new gateway process takes over the same limb (the last one was killed).
  const int64_t restarted_ms = WallMs();
  gateway = StartGateway(link, dir + "/gateway2.log", dir + "/sessions.db");
  stub = ConnectActive(*gateway, &status);
  ASSERT_NE(stub, nullptr) << gateway->Log();

  // 6. The same sequence unfiltered leaves the circle.
  v1::RunSequenceRequest raw_req;
  raw_req.set_sequence("diamond");
  raw_req.set_filtered(false);
  v1::RunSequenceResponse raw;
  s = stub->RunSequence(Ctx(60).get(), raw_req, &raw);
  ASSERT_TRUE(s.ok()) << s.error_message();
  std::printf("unfiltered diamond: max ||theta|| %.1f deg, first unsafe at %.2f s\n",
              raw.max_theta_norm_deg(), raw.first_unsafe_time_s());
  EXPECT_GT(raw.max_theta_norm_deg(), 30.0);
  EXPECT_GT(raw.first_unsafe_time_s(), 0.0);
  EXPECT_EQ(raw.interventions(), 0);

  // 7. Both sessions are runs with their trajectories.
  {
    auto store = cosafe::store::MetricsStore::Open(dir + "/sessions.db");
    ASSERT_TRUE(store.ok()) << store.status();
    for (const std::string& id : {filtered.run_id(), raw.run_id()}) {
      ASSERT_FALSE(id.empty());
      auto rec = (*store)->GetRun(id);
      ASSERT_TRUE(rec.ok()) << rec.status();
      EXPECT_EQ(rec->status, cosafe::store::RunStatus::kFinished);
      auto tr = (*store)->GetTrajectory(id, "limb/decisions", 0);
      ASSERT_TRUE(tr.ok()) << tr.status();
      EXPECT_GE(tr->frame_count(), 330);
      auto states = (*store)->GetTrajectory(id, "limb/states", 0);
      ASSERT_TRUE(states.ok()) << states.status();
      EXPECT_GE(states->frame_count(), 33 * 45);  // ~50 Hz
    }
  }

  emulator.Signal(SIGTERM);
  ASSERT_EQ(emulator.Wait(std::chrono::milliseconds(3000)).value_or(-1), 0) << emulator.Log();
  const std::vector<DutyRow> rows = ReadDuties(duties);
  int64_t last_on = -1;
  bool on_before_kill = false;
  for (const DutyRow& r : rows) {
    if (r.wall_ms >= restarted_ms) break;
    if (r.on) last_on = r.wall_ms;
    if (r.on && r.wall_ms < killed_ms && r.wall_ms > killed_ms - 100) on_before_kill = true;
  }
  ASSERT_TRUE(on_before_kill) << "coils were not on when the gateway was killed";
  const int64_t off_after = last_on - killed_ms;
  std::printf("gateway killed: coils off %lld ms later\n", static_cast<long long>(off_after));
  EXPECT_LE(off_after, 200 + 20);
}

#ifdef COSAFE_FIL_BINARY
double MonotonicMs() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

// The real firmware on simavr (cosafe-limb-fil) behind the gateway: it
// answers the handshake, takes the gateway's commands, and when the gateway
// is killed its own guard turns every coil off within 200 ms.
TEST_F(LimbGatewaySystem, FirmwareInTheLoopTurnsEveryCoilOffWithin200MsOfAKilledGateway) {
  const std::string dir = *dir_ + "/fil";
  std::filesystem::create_directories(dir);
  const std::string link = dir + "/limb0";
  const std::string duties = dir + "/duties.csv";
  ChildProcess fil({COSAFE_FIL_BINARY, "--elf", COSAFE_FIRMWARE_ELF, "--link", link, "--log-duties", duties},
                   dir + "/fil.log");
  ASSERT_TRUE(WaitFor([&] { return std::filesystem::exists(link); }, std::chrono::milliseconds(5000)))
      << fil.Log();
  std::unique_ptr<ChildProcess> gateway = StartGateway(link, dir + "/gateway.log", dir + "/sessions.db");
  v1::LimbStatus status;
  auto stub = ConnectActive(*gateway, &status);
  ASSERT_NE(stub, nullptr) << gateway->Log() << fil.Log();
  EXPECT_EQ(status.firmware_version(), "1.0.0");
  v1::SendCommandRequest cmd;
  cmd.set_discrete_action(0);
  cmd.set_timeout_ms(5000);
  v1::SendCommandResponse out;
  ASSERT_TRUE(stub->SendCommand(Ctx(2).get(), cmd, &out).ok());
  ASSERT_TRUE(out.accepted()) << out.message();
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  const double killed_ms = MonotonicMs();
  gateway->Signal(SIGKILL);
  ASSERT_TRUE(gateway->Wait(std::chrono::milliseconds(2000)).has_value());
  std::this_thread::sleep_for(std::chrono::milliseconds(600));
  fil.Signal(SIGTERM);
  fil.Wait(std::chrono::milliseconds(3000));
  std::ifstream in(duties);
  std::string line;
  std::getline(in, line);
  double off_at = -1.0;  // the first all-off row after the kill (rows log every change)
  bool on_before_kill = false;
  while (std::getline(in, line)) {
    double wall = 0;
    unsigned long long sim = 0;
    int d[4] = {0, 0, 0, 0};
    if (std::sscanf(line.c_str(), "%lf,%llu,%d,%d,%d,%d", &wall, &sim, &d[0], &d[1], &d[2], &d[3]) != 6) continue;
    const bool on = d[0] > 0 || d[1] > 0 || d[2] > 0 || d[3] > 0;
    if (on && wall < killed_ms && wall > killed_ms - 100) on_before_kill = true;
    if (!on && wall >= killed_ms && off_at < 0.0) off_at = wall;
  }
  ASSERT_TRUE(on_before_kill) << "coils were not on at the pins when the gateway was killed";
  ASSERT_GE(off_at, 0.0) << "the coils never went off";
  std::printf("firmware in the loop: gateway killed, coils off at the pins %.1f ms later\n", off_at - killed_ms);
  EXPECT_LE(off_at - killed_ms, 200.0 + 20.0);
}
#endif

}  // namespace
