// The limb gateway's gRPC control plane (cosafe.limb.v1.LimbGateway) over
// the service and the firmware emulator on a pty, on 127.0.0.1: status,
// the lifecycle RPCs, validation (INVALID_ARGUMENT naming the field,
// NOT_FOUND for another device, PERMISSION_DENIED for unfiltered
// sequences), the state stream, SendCommand, and UNAVAILABLE while the
// serial link is down.
#include <stdlib.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>

#include "clients/limb_emulator/limb_emulator.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "services/common/grpc_server.h"
#include "services/limb_gateway/limb_gateway_grpc.h"
#include "services/limb_gateway/limb_gateway_service.h"
#include "tests/libs/safety/limb_test_critic.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::limb::v1;
using Clock = std::chrono::steady_clock;

template <typename Pred>
bool WaitFor(Pred pred, std::chrono::milliseconds limit) {
  const auto deadline = Clock::now() + limit;
  while (Clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return pred();
}

std::unique_ptr<grpc::ClientContext> Ctx() {
  auto c = std::make_unique<grpc::ClientContext>();
  c->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(3));
  return c;
}

class LimbGatewayGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/cosafe-limb-grpc-XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    limb::LimbEmulatorOptions eo;
    eo.link_path = dir_ + "/limb0";
    auto e = limb::LimbEmulator::Create(eo);
    ASSERT_TRUE(e.ok()) << e.status();
    emulator_ = std::move(*e);
    ASSERT_TRUE(emulator_->Start().ok());
    LimbGatewayOptions o;
    o.serial.path = eo.link_path;
    o.device_id = "limb7";
    auto g = LimbGatewayService::Create(o, nullptr, std::make_unique<safety::testing::AnalyticLimbCritic>());
    ASSERT_TRUE(g.ok()) << g.status();
    gateway_ = std::move(*g);
    ASSERT_TRUE(gateway_->Start().ok());
    handler_ = std::make_unique<LimbGatewayGrpc>(gateway_.get());
    auto started = StartGrpcServer("127.0.0.1:0", {handler_.get()}, {kLimbGatewayServiceName});
    ASSERT_TRUE(started.ok()) << started.status();
    server_ = std::move(started->server);
    stub_ = v1::LimbGateway::NewStub(MakeServiceChannel("127.0.0.1:" + std::to_string(started->port)));
    ASSERT_TRUE(WaitFor([&] { return gateway_->status().connected && gateway_->last_sample().has_value(); },
                        std::chrono::milliseconds(3000)));
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
    gateway_.reset();
    emulator_.reset();
    std::filesystem::remove_all(dir_);
  }

  v1::LimbStatus Status() {
    v1::LimbStatus st;
    EXPECT_TRUE(stub_->GetStatus(Ctx().get(), v1::GetStatusRequest(), &st).ok());
    return st;
  }

  std::string dir_;
  std::unique_ptr<limb::LimbEmulator> emulator_;
  std::unique_ptr<LimbGatewayService> gateway_;
  std::unique_ptr<LimbGatewayGrpc> handler_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<v1::LimbGateway::Stub> stub_;
};

TEST_F(LimbGatewayGrpcTest, LifecycleOverRpcAndTheStatusItReports) {
  v1::LimbStatus st = Status();
  EXPECT_TRUE(st.connected());
  EXPECT_EQ(st.device_id(), "limb7");
  EXPECT_EQ(st.firmware_version(), "1.0.0");
  EXPECT_EQ(st.lifecycle(), v1::LIFECYCLE_STATE_INACTIVE);
  v1::ConfigureRequest conf;
  conf.set_eps2(3.5);
  conf.set_max_duty(0.8);
  v1::ConfigureResponse conf_out;
  ASSERT_TRUE(stub_->Configure(Ctx().get(), conf, &conf_out).ok());
  EXPECT_EQ(conf_out.eps2(), 3.5);
  v1::LifecycleResponse life;
  ASSERT_TRUE(stub_->Activate(Ctx().get(), v1::ActivateRequest(), &life).ok());
  EXPECT_EQ(life.lifecycle(), v1::LIFECYCLE_STATE_ACTIVE);
  // Configure is refused while ACTIVE.
  EXPECT_EQ(stub_->Configure(Ctx().get(), conf, &conf_out).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  v1::SendCommandRequest cmd;
  cmd.set_discrete_action(0);
  cmd.set_timeout_ms(500);
  cmd.set_issued_timestamp_ns(  // the issuer's steady clock, the gateway's too (same host)
      std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count());
  v1::SendCommandResponse out;
  ASSERT_TRUE(stub_->SendCommand(Ctx().get(), cmd, &out).ok());
  EXPECT_TRUE(out.accepted()) << out.DebugString();
  EXPECT_TRUE(out.filtered());
  EXPECT_EQ(out.applied_discrete_action(), 0);
  ASSERT_TRUE(WaitFor([&] { return emulator_->AppliedDuties()[0] == 800; }, std::chrono::milliseconds(200)))
      << "the gateway's configured 0.8 duty cap";
  v1::EmergencyStopRequest estop;
  estop.set_reason("rpc test");
  ASSERT_TRUE(stub_->EmergencyStop(Ctx().get(), estop, &life).ok());
  st = Status();
  EXPECT_TRUE(st.safe_state_latched());
  EXPECT_EQ(st.lifecycle(), v1::LIFECYCLE_STATE_INACTIVE);
  EXPECT_EQ(stub_->Activate(Ctx().get(), v1::ActivateRequest(), &life).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  v1::SetSafeStateRequest release;
  release.set_release(true);
  v1::SetSafeStateResponse rel_out;
  ASSERT_TRUE(stub_->SetSafeState(Ctx().get(), release, &rel_out).ok());
  EXPECT_FALSE(rel_out.safe_state_latched());
  ASSERT_TRUE(stub_->Activate(Ctx().get(), v1::ActivateRequest(), &life).ok());
  ASSERT_TRUE(stub_->Deactivate(Ctx().get(), v1::DeactivateRequest(), &life).ok());
  EXPECT_EQ(life.lifecycle(), v1::LIFECYCLE_STATE_INACTIVE);
  st = Status();
  EXPECT_EQ(st.commands_applied(), 1);
  EXPECT_GT(st.sensor_samples(), 0);
  EXPECT_GT(st.latency_samples(), 0);
}

TEST_F(LimbGatewayGrpcTest, BadRequestsAreRefusedNamingTheField) {
  v1::ConfigureRequest conf;
  conf.set_max_duty(1.5);
  v1::ConfigureResponse conf_out;
  grpc::Status s = stub_->Configure(Ctx().get(), conf, &conf_out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("max_duty"), std::string::npos) << s.error_message();
  v1::GetStatusRequest other;
  other.set_device_id("limb0");
  v1::LimbStatus st;
  EXPECT_EQ(stub_->GetStatus(Ctx().get(), other, &st).error_code(), grpc::StatusCode::NOT_FOUND);
  v1::SendCommandRequest none;
  none.set_timeout_ms(100);
  v1::SendCommandResponse out;
  s = stub_->SendCommand(Ctx().get(), none, &out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("command"), std::string::npos);
  v1::SendCommandRequest no_timeout;
  no_timeout.set_discrete_action(1);
  s = stub_->SendCommand(Ctx().get(), no_timeout, &out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("timeout_ms"), std::string::npos);
  v1::SendCommandRequest bad_move;
  bad_move.set_discrete_action(9);
  bad_move.set_timeout_ms(100);
  s = stub_->SendCommand(Ctx().get(), bad_move, &out);
  EXPECT_NE(s.error_message().find("discrete_action"), std::string::npos);
  v1::RunSequenceRequest seq;
  seq.set_sequence("circle");
  v1::RunSequenceResponse seq_out;
  s = stub_->RunSequence(Ctx().get(), seq, &seq_out);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("sequence"), std::string::npos);
  seq.set_sequence("diamond");
  seq.set_filtered(false);
  EXPECT_EQ(stub_->RunSequence(Ctx().get(), seq, &seq_out).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  seq.set_filtered(true);
  EXPECT_EQ(stub_->RunSequence(Ctx().get(), seq, &seq_out).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);  // not ACTIVE
  v1::SetSafeStateRequest both;
  both.set_latch(true);
  both.set_release(true);
  v1::SetSafeStateResponse ss;
  EXPECT_EQ(stub_->SetSafeState(Ctx().get(), both, &ss).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(gateway_->status().commands_applied, 0);
}

TEST_F(LimbGatewayGrpcTest, StreamStateDeliversTheSensorRateAndCommandsNeedTheLink) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  v1::StreamStateRequest req;
  req.set_decimation(1);
  auto reader = stub_->StreamState(&ctx, req);
  v1::LimbState st;
  int n = 0;
  uint64_t last = 0;
  const auto t0 = Clock::now();
  while (Clock::now() - t0 < std::chrono::seconds(1) && reader->Read(&st)) {
    EXPECT_GT(st.sequence_number(), last);
    last = st.sequence_number();
    EXPECT_EQ(st.device_id(), "limb7");
    ++n;
  }
  ctx.TryCancel();
  std::printf("StreamState: %d states in 1 s\n", n);
  EXPECT_GE(n, 40);
  EXPECT_LE(n, 55);
  ASSERT_TRUE(emulator_->Unplug().ok());
  ASSERT_TRUE(WaitFor([&] { return !gateway_->status().connected; }, std::chrono::milliseconds(1000)));
  v1::SendCommandRequest cmd;
  cmd.set_discrete_action(0);
  cmd.set_timeout_ms(100);
  v1::SendCommandResponse out;
  EXPECT_EQ(stub_->SendCommand(Ctx().get(), cmd, &out).error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_FALSE(Status().connected());
}

}  // namespace
}  // namespace cosafe::services
