// cosafe-policy-server: the policy-server service as a process
// (policy_server_service.h). The algorithms come from --experiment FILE.yaml;
// with --listen HOST:PORT the process starts idle instead and serves
// cosafe.policy.v1.PolicyServer, whose Configure sets up each run
// (policy_server_grpc.h); the per-run flags are then unused.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "CLI/CLI.hpp"
#include "libs/core/status.h"
#include "services/common/service_main.h"
#include "services/common/spec_flags.h"
#include "services/policy_server/policy_server_service.h"
#ifdef COSAFE_HAVE_POLICY_SERVER_GRPC
#include "services/common/grpc_server.h"
#include "services/policy_server/policy_server_grpc.h"
#endif

int main(int argc, char** argv) {
  using namespace cosafe::services;  // NOLINT(build/namespaces): a thin main
  CLI::App app{"cosafe-policy-server: answers observations with nominal actions of the run's "
               "newest policy weights"};
  CommonFlags common;
  SpecFlags spec_flags;
  AddCommonFlags(&app, &common);
  AddSpecFlags(&app, &spec_flags);
#ifdef COSAFE_HAVE_POLICY_SERVER_GRPC
  GrpcSecurityOptions security;
  AddGrpcSecurityFlags(&app, &security);
#endif
  std::optional<uint64_t> seed;
  std::optional<int64_t> random_steps;
  std::optional<double> secondary_probability;
  std::optional<std::string> secondary_policy;
  std::string primary_policy = "task";
  bool deterministic = false;
  double policy_wait_s = 10.0;
  app.add_option("--seed", seed, "seed of the random streams (default: the first run seed)");
  app.add_option("--primary-policy", primary_policy, "PolicyUpdate.policy answering")
      ->capture_default_str();
  app.add_option("--secondary-policy", secondary_policy,
                 "second policy of the behaviour mix (default: the experiment's)");
  app.add_option("--secondary-probability", secondary_probability,
                 "per-episode probability of the secondary policy (default: the experiment's)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--random-steps", random_steps,
                 "warm-up transitions with uniform random actions (default: the experiment's)")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--deterministic", deterministic, "act with the policy's mode");
  app.add_option("--policy-wait", policy_wait_s, "seconds to wait for the first weights")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);

#ifdef COSAFE_HAVE_POLICY_SERVER_GRPC
  if (!common.listen.empty()) {
    return RunGrpcHostMain(
        "cosafe-policy-server", common, common.listen,
        [](cosafe::transport::Bus* bus,
           const std::string& listen) -> absl::StatusOr<std::unique_ptr<GrpcHost>> {
          COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<PolicyServerGrpcHost> host,
                                  PolicyServerGrpcHost::Start(bus, listen));
          return std::unique_ptr<GrpcHost>(std::move(host));
        },
        security);
  }
#endif

  return RunServiceMain("cosafe-policy-server", common, [&](cosafe::transport::Bus* bus)
                                                            -> absl::StatusOr<ServiceLaunch> {
    COSAFE_ASSIGN_OR_RETURN(auto spec, LoadSpecFromFlags(spec_flags));
    const uint64_t run_seed = seed.value_or(FirstRunSeed(spec));
    COSAFE_ASSIGN_OR_RETURN(cosafe::sim::EnvFactory env, EnvFactoryForSpec(spec, run_seed));
    COSAFE_ASSIGN_OR_RETURN(EnvSpaces spaces, SpacesOf(env));
    COSAFE_ASSIGN_OR_RETURN(BehaviourDefaults behaviour, BehaviourForSpec(spec, run_seed));
    PolicyServerOptions options;
    options.run_id = common.run_id;
    COSAFE_ASSIGN_OR_RETURN(options.factory, AlgorithmFactoryForSpec(spec, run_seed));
    options.primary_policy = primary_policy;
    options.secondary_policy = secondary_policy.value_or(behaviour.secondary_policy);
    options.secondary_episode_probability =
        secondary_probability.value_or(behaviour.secondary_probability);
    options.random_steps = random_steps.value_or(behaviour.random_steps);
    options.deterministic = deterministic;
    options.action_space = spaces.action;
    options.seed = run_seed;
    options.policy_wait = absl::Seconds(policy_wait_s);
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<PolicyServerService> svc,
                            PolicyServerService::Create(bus, std::move(options)));
    ServiceLaunch launch;
    launch.description = svc->Describe();
    launch.service = std::move(svc);
    return launch;
  });
}
