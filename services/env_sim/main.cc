// cosafe-env-sim: the env-sim service as a process (env_sim_service.h).
// One-run mode (--run-id): the environment comes from --experiment
// FILE.yaml (or --env NAME). Host mode (--listen HOST:PORT): starts idle and
// serves cosafe.envsim.v1.EnvSim (env_sim_grpc.h); the learner configures
// each (run_id, env_id) over gRPC.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "CLI/CLI.hpp"
#include "libs/core/status.h"
#include "services/common/grpc_server.h"
#include "services/common/service_main.h"
#include "services/common/spec_flags.h"
#include "services/env_sim/env_sim_grpc.h"
#include "services/env_sim/env_sim_service.h"

int main(int argc, char** argv) {
  using namespace cosafe::services;  // NOLINT(build/namespaces): a thin main
  CLI::App app{"cosafe-env-sim: steps a vectorised environment for a run (Observation, Action, "
               "Transition topics)"};
  CommonFlags common;
  SpecFlags spec_flags;
  AddCommonFlags(&app, &common);
  AddSpecFlags(&app, &spec_flags);
  GrpcSecurityOptions security;
  AddGrpcSecurityFlags(&app, &security);
  uint32_t env_id = 0;
  int num_envs = 0;
  std::optional<uint64_t> seed;
  int64_t max_transitions = 0;
  app.add_option("--env-id", env_id, "batch id of this vector env within the run");
  app.add_option("--num-envs", num_envs, "instances (0: the experiment's num_envs)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", seed, "VecEnv seed (default: the experiment's first run seed)");
  app.add_option("--max-transitions", max_transitions, "stop after this many env transitions (0: never)")
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  if (!common.listen.empty()) {
    return RunGrpcHostMain(
        "cosafe-env-sim", common, common.listen,
        [](cosafe::transport::Bus* bus,
           const std::string& listen) -> absl::StatusOr<std::unique_ptr<GrpcHost>> {
          COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<EnvSimGrpcHost> host,
                                  EnvSimGrpcHost::Start(bus, listen));
          return std::unique_ptr<GrpcHost>(std::move(host));
        },
        security);
  }

  return RunServiceMain("cosafe-env-sim", common, [&](cosafe::transport::Bus* bus)
                                                      -> absl::StatusOr<ServiceLaunch> {
    COSAFE_ASSIGN_OR_RETURN(auto spec, LoadSpecFromFlags(spec_flags));
    const uint64_t run_seed = seed.value_or(FirstRunSeed(spec));
    EnvSimOptions options;
    options.run_id = common.run_id;
    options.env_id = env_id;
    COSAFE_ASSIGN_OR_RETURN(options.factory, EnvFactoryForSpec(spec, run_seed));
    options.num_envs = num_envs > 0 ? num_envs : (spec.has_num_envs() ? spec.num_envs() : 1);
    options.seed = run_seed;
    options.max_transitions = max_transitions;
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<EnvSimService> svc,
                            EnvSimService::Create(bus, std::move(options)));
    ServiceLaunch launch;
    launch.description = svc->Describe();
    EnvSimService* raw = svc.get();
    launch.finished = [raw] { return raw->Outcome(); };
    launch.service = std::move(svc);
    return launch;
  });
}
