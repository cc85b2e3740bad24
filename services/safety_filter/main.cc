// cosafe-safety-filter: the safety-filter service as a process
// (safety_filter_service.h). Mode, eps2 and the critic come from
// --experiment FILE.yaml; --mode and --eps2 override them. With --listen
// HOST:PORT it starts idle and serves the SafetyFilter gRPC control plane
// instead (safety_filter_grpc.h): runs are configured remotely.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "CLI/CLI.hpp"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "services/common/service_main.h"
#include "services/common/spec_flags.h"
#include "services/safety_filter/safety_filter_service.h"
#ifdef COSAFE_HAVE_SAFETY_FILTER_GRPC
#include "services/common/grpc_server.h"
#include "services/safety_filter/safety_filter_grpc.h"
#endif

namespace {

namespace v1 = ::cosafe::experiment::v1;
using cosafe::services::SafetyFilterMode;

SafetyFilterMode ModeOf(const v1::ExperimentSpec& spec) {
  switch (spec.safety().mode()) {
    case v1::SAFETY_MODE_CBF_QP: return SafetyFilterMode::kCbfQp;
    case v1::SAFETY_MODE_Q_FILTER: return SafetyFilterMode::kQFilter;
    default: return SafetyFilterMode::kNone;
  }
}

}  // namespace

int main(int argc, char** argv) {
  using namespace cosafe::services;  // NOLINT(build/namespaces): a thin main
  CLI::App app{"cosafe-safety-filter: filters nominal actions (none, cbf_qp, q_filter eq. 3.5)"};
  CommonFlags common;
  SpecFlags spec_flags;
  AddCommonFlags(&app, &common);
  AddSpecFlags(&app, &spec_flags);
#ifdef COSAFE_HAVE_SAFETY_FILTER_GRPC
  GrpcSecurityOptions security;
  AddGrpcSecurityFlags(&app, &security);
#endif
  std::optional<std::string> mode_name;
  std::optional<double> eps2;
  std::optional<uint64_t> seed;
  std::string critic_policy = "safety";
  app.add_option("--mode", mode_name, "none, cbf_qp or q_filter (default: the experiment's)");
  app.add_option("--eps2", eps2, "q_filter threshold (default: the experiment's fixed eps2, else 0)");
  app.add_option("--critic-policy", critic_policy, "PolicyUpdate.policy holding Q_safe")
      ->capture_default_str();
  app.add_option("--seed", seed, "run seed (default: the first run seed)");
  CLI11_PARSE(app, argc, argv);

  if (!common.listen.empty()) {
#ifdef COSAFE_HAVE_SAFETY_FILTER_GRPC
    return RunGrpcHostMain(
        "cosafe-safety-filter", common, common.listen,
        [](cosafe::transport::Bus* bus,
           const std::string& listen) -> absl::StatusOr<std::unique_ptr<GrpcHost>> {
          COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<SafetyFilterGrpcHost> host,
                                  SafetyFilterGrpcHost::Start(bus, listen));
          return std::unique_ptr<GrpcHost>(std::move(host));
        },
        security);
#else
    std::fprintf(stderr, "cosafe-safety-filter: built without gRPC, --listen is unavailable\n");
    return 1;
#endif
  }

  return RunServiceMain("cosafe-safety-filter", common, [&](cosafe::transport::Bus* bus)
                                                            -> absl::StatusOr<ServiceLaunch> {
    COSAFE_ASSIGN_OR_RETURN(auto spec, LoadSpecFromFlags(spec_flags));
    const uint64_t run_seed = seed.value_or(FirstRunSeed(spec));
    COSAFE_ASSIGN_OR_RETURN(cosafe::sim::EnvFactory env, EnvFactoryForSpec(spec, run_seed));
    COSAFE_ASSIGN_OR_RETURN(EnvSpaces spaces, SpacesOf(env));
    SafetyFilterOptions options;
    options.run_id = common.run_id;
    options.mode = ModeOf(spec);
    if (mode_name.has_value()) {
      COSAFE_ASSIGN_OR_RETURN(options.mode, SafetyFilterModeFromName(*mode_name));
    }
    const v1::Eps2& spec_eps2 = spec.safety().q_filter().eps2();
    options.eps2 = eps2.value_or(spec_eps2.source_case() == v1::Eps2::kFixed ? spec_eps2.fixed()
                                                                             : 0.0);
    options.critic_policy = critic_policy;
    options.action_space = spaces.action;
    if (options.mode == SafetyFilterMode::kQFilter) {
      COSAFE_ASSIGN_OR_RETURN(options.critic_factory, CriticFactoryForSpec(spec, run_seed));
    }
    if (options.mode == SafetyFilterMode::kCbfQp) {
      if (spec.environment().kind_case() != v1::Environment::kMultiAgent) {
        return absl::InvalidArgumentError("mode cbf_qp needs environment.multi_agent");
      }
      const v1::MultiAgentEnv& world = spec.environment().multi_agent();
      COSAFE_ASSIGN_OR_RETURN(options.world, cosafe::experiment::ToMultiAgentOptions(world));
      COSAFE_ASSIGN_OR_RETURN(options.cbf_qp, cosafe::experiment::ToCbfQpFilterOptions(
                                                  spec.safety().cbf_qp(), world));
    }
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<SafetyFilterService> svc,
                            SafetyFilterService::Create(bus, std::move(options)));
    ServiceLaunch launch;
    launch.description = svc->Describe();
    launch.service = std::move(svc);
    return launch;
  });
}
