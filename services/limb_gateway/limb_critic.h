// Where the gateway's Q_safe comes from: a run of the soft-limb experiment
// (examples/soft_limb_safety_filter.yaml) in a metrics store — its spec, its
// artifact checkpoints/safety.ckpt and its Alg. 1 eps2 (tag "eps2") — or an
// experiment file plus a checkpoint file copied to the lab PC. The spec
// gives the critic's network shapes and the limb model the critic was
// trained on (discrete duty, off action, decision period), which the
// gateway's filter then uses.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/soft_limb.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::services {

struct LoadedLimbCritic {
  std::unique_ptr<safety::SafetyCritic> critic;
  std::optional<double> eps2;    // Alg. 1's, when the run recorded one
  std::string source;            // "run <id> in <db>" or "<checkpoint file>"
  sim::SoftLimbOptions limb;     // the model the critic was trained on
};

// FailedPrecondition when the run is not a soft-limb Q-filter experiment,
// NotFound when it has no checkpoints/safety.ckpt.
absl::StatusOr<LoadedLimbCritic> LoadLimbCriticFromRun(MetricsReader& reader,
                                                      const std::string& run_id);
// The experiment file (YAML) and the safety agent's checkpoint file.
absl::StatusOr<LoadedLimbCritic> LoadLimbCriticFromFiles(const std::string& experiment_path,
                                                        const std::string& checkpoint_path);

}  // namespace cosafe::services
