#include "clients/cli/remote_commands.h"

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "clients/cli/progress_bar.h"
#include "grpcpp/grpcpp.h"
#include "proto/cosafe/experiments/v1/experiments_service.grpc.pb.h"
#include "services/common/grpc_security.h"
#include "services/common/grpc_server.h"

namespace cosafe::cli {
namespace {

namespace pb = ::cosafe::experiments::v1;

// TLS and token as main.cc's --tls-ca/--tls-cert/--token-file set them
// (services::SetProcessGrpcClientSecurity); plaintext by default.
std::shared_ptr<grpc::Channel> Channel(const std::string& server) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  return services::MakeProcessChannel(server, std::move(args));
}

std::string PhaseLabel(pb::RunPhase phase) {
  switch (phase) {
    case pb::RUN_PHASE_QUEUED: return "queued";
    case pb::RUN_PHASE_STARTING: return "starting";
    case pb::RUN_PHASE_TRAINING: return "train";
    case pb::RUN_PHASE_SEARCHING_EPS2: return "eps2 search (Alg. 1)";
    case pb::RUN_PHASE_EVALUATING: return "evaluation";
    case pb::RUN_PHASE_SWEEPING: return "eps2 sweep";
    case pb::RUN_PHASE_REPORTING: return "report";
    case pb::RUN_PHASE_DONE: return "done";
    default: return "unknown";
  }
}

}  // namespace

absl::Status SubmitCommand(const SubmitArgs& args, std::ostream& out) {
  if (args.timeout_seconds <= 0) return absl::InvalidArgumentError("--timeout must be > 0");
  std::ifstream in(args.experiment_file, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot read ", args.experiment_file));
  std::stringstream text;
  text << in.rdbuf();
  pb::SubmitRequest req;
  req.set_yaml(text.str());
  req.set_variant(args.variant);
  for (const std::string& o : args.overrides) req.add_overrides(o);
  req.set_validate_only(args.validate_only);
  auto stub = pb::Experiments::NewStub(Channel(args.server));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::seconds(args.timeout_seconds));
  pb::SubmitResponse resp;
  const grpc::Status s = stub->Submit(&context, req, &resp);
  if (!s.ok()) return services::FromGrpcStatus(s, absl::StrCat("submit to ", args.server));
  if (args.validate_only) {
    out << "valid: " << resp.resolved_spec().name() << ", " << resp.seeds_size()
        << " run(s) would start\n";
    return absl::OkStatus();
  }
  for (const std::string& id : resp.run_ids()) out << "run " << id << "\n";
  out.flush();
  if (!args.watch) return absl::OkStatus();
  for (const std::string& id : resp.run_ids()) {
    WatchArgs w;
    w.run_id = id;
    w.server = args.server;
    if (absl::Status ws = WatchCommand(w, out); !ws.ok()) return ws;
  }
  return absl::OkStatus();
}

absl::Status WatchCommand(const WatchArgs& args, std::ostream& out) {
  if (args.run_id.empty()) return absl::InvalidArgumentError("RUN is required");
  // Fail fast when the server is down: wait at most 5 s for the connection.
  auto channel = Channel(args.server);
  if (!channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(5))) {
    return absl::UnavailableError(absl::StrCat("no learner at ", args.server));
  }
  auto stub = pb::Experiments::NewStub(channel);
  grpc::ClientContext context;  // a stream lasts as long as the run; no overall deadline
  pb::WatchRequest req;
  req.set_run_id(args.run_id);
  std::unique_ptr<grpc::ClientReader<pb::RunProgress>> reader = stub->Watch(&context, req);
  std::unique_ptr<ProgressBar> bar;
  pb::RunProgress p;
  pb::RunProgress last;
  std::string label;
  while (reader->Read(&p)) {
    if (bar == nullptr && !args.quiet) {
      ProgressBarOptions o;
      o.total_steps = p.total_steps();
      o.interactive = StdoutIsTerminal();
      if (o.interactive) o.terminal_columns = StdoutColumns();
      auto created = ProgressBar::Create(out, o);
      if (created.ok()) bar = std::move(*created);
    }
    if (bar != nullptr) {
      ProgressSample sample;
      sample.step = p.steps();
      sample.mean_return =
          p.has_mean_return() ? p.mean_return() : std::numeric_limits<double>::quiet_NaN();
      sample.safety_rate =
          p.has_safety_rate() ? p.safety_rate() : std::numeric_limits<double>::quiet_NaN();
      label = PhaseLabel(p.phase());
      sample.phase = label;
      bar->Update(sample);
    }
    last = p;
  }
  if (bar != nullptr) bar->Finish();
  const grpc::Status s = reader->Finish();
  if (!s.ok()) return services::FromGrpcStatus(s, absl::StrCat("watch ", args.run_id, " at ", args.server));
  const std::string status = ::cosafe::metrics::v1::RunStatus_Name(last.status());
  out << "run " << args.run_id << ": " << status
      << (last.message().empty() ? "" : absl::StrCat(" (", last.message(), ")")) << "\n";
  switch (last.status()) {
    case ::cosafe::metrics::v1::RUN_STATUS_FINISHED: return absl::OkStatus();
    case ::cosafe::metrics::v1::RUN_STATUS_CANCELLED:
      return absl::CancelledError(absl::StrCat("run ", args.run_id, " was cancelled"));
    default:
      return absl::AbortedError(absl::StrCat("run ", args.run_id, " ended ", status, ": ",
                                             last.message()));
  }
}

}  // namespace cosafe::cli
