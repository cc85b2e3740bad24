#include "libs/experiment/policy_eval.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/spec_convert.h"
#include "libs/metrics/safety_rate.h"
#include "libs/sim/vec_env.h"

namespace cosafe::experiment {
namespace {

absl::Status Annotate(const absl::Status& s, absl::string_view policy, int episode) {
  if (s.ok()) return s;
  return absl::Status(s.code(),
                      absl::StrCat("evaluating \"", policy, "\", episode ", episode, ": ",
                                   s.message()));
}

void AppendFrame(const Eigen::VectorXd& state, const Eigen::VectorXd& action, bool intervened,
                 std::vector<double>* data) {
  data->insert(data->end(), state.data(), state.data() + state.size());
  data->insert(data->end(), action.data(), action.data() + action.size());
  data->push_back(intervened ? 1.0 : 0.0);
}

struct ActScratch {
  rl::Algorithm* algorithm = nullptr;
  bool deterministic = true;
  Eigen::MatrixXd obs;
  Eigen::MatrixXd actions;
};

}  // namespace

ActionFn ActionFnOf(rl::Algorithm* algorithm, bool deterministic) {
  auto s = std::make_shared<ActScratch>();
  s->algorithm = algorithm;
  s->deterministic = deterministic;
  return [s](const Eigen::VectorXd& obs, Eigen::VectorXd* action) -> absl::Status {
    if (s->algorithm == nullptr) return absl::InvalidArgumentError("ActionFnOf: algorithm is null");
    if (s->obs.rows() != obs.size() || s->obs.cols() != 1) s->obs.resize(obs.size(), 1);
    s->obs.col(0) = obs;
    COSAFE_RETURN_IF_ERROR(s->algorithm->Act(s->obs, s->deterministic, &s->actions));
    if (s->actions.cols() != 1) {
      return absl::InternalError(absl::StrCat(s->algorithm->name(), ".Act returned ",
                                              s->actions.cols(), " columns for 1 observation"));
    }
    if (action->size() != s->actions.rows()) action->resize(s->actions.rows());
    *action = s->actions.col(0);
    return absl::OkStatus();
  };
}

ActionFn UniformRandomActionFn(const sim::Space& space, uint64_t seed) {
  auto rng = std::make_shared<core::RandomStream>(seed);
  const bool finite =
      space.is_discrete() ? space.n >= 1 : (space.low.allFinite() && space.high.allFinite());
  return [space, rng, finite](const Eigen::VectorXd&, Eigen::VectorXd* action) -> absl::Status {
    if (!finite) {
      return absl::InvalidArgumentError(absl::StrCat(
          "UniformRandomActionFn: the action space must be bounded, got ", space.DebugString()));
    }
    if (space.is_discrete()) {
      if (action->size() != 1) action->resize(1);
      (*action)[0] = static_cast<double>(rng->UniformInt(static_cast<uint64_t>(space.n)));
      return absl::OkStatus();
    }
    if (action->size() != space.low.size()) action->resize(space.low.size());
    for (Eigen::Index i = 0; i < space.low.size(); ++i) {
      (*action)[i] = rng->Uniform(space.low[i], space.high[i]);
    }
    return absl::OkStatus();
  };
}

absl::Status ValidateEpisodeEvalOptions(const EpisodeEvalOptions& o) {
  if (o.episodes < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("EpisodeEvalOptions.episodes must be >= 1, got ", o.episodes));
  }
  if (o.record_trajectories < 0 || o.record_trajectories > o.episodes) {
    return absl::InvalidArgumentError(
        absl::StrCat("EpisodeEvalOptions.record_trajectories must be in [0, episodes = ",
                     o.episodes, "], got ", o.record_trajectories));
  }
  if (o.max_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("EpisodeEvalOptions.max_steps must be >= 0, got ", o.max_steps));
  }
  if (o.max_episode_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "EpisodeEvalOptions.max_episode_steps must be >= 1, got ", o.max_episode_steps));
  }
  return absl::OkStatus();
}

absl::StatusOr<PolicyEval> EvaluateEpisodes(const sim::EnvFactory& factory, const ActionFn& task,
                                            safety::SafetyCritic* critic, double eps2,
                                            const EpisodeEvalOptions& options,
                                            absl::string_view policy_name,
                                            std::vector<EpisodeTrajectory>* trajectories) {
  COSAFE_RETURN_IF_ERROR(ValidateEpisodeEvalOptions(options));
  if (!factory) return absl::InvalidArgumentError("EvaluateEpisodes: factory is empty");
  if (!task) return absl::InvalidArgumentError("EvaluateEpisodes: task policy is empty");
  if (critic != nullptr) COSAFE_RETURN_IF_ERROR(core::RequireFinite("eps2", eps2));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> env, factory());
  const sim::Space& action_space = env->action_space();
  const bool box = !action_space.is_discrete();
  const int64_t step_cap = options.max_steps > 0 ? options.max_steps : options.max_episode_steps;

  safety::QSafetyFilter filter(critic, critic != nullptr ? eps2 : 0.0);
  PolicyEval e;
  e.policy = std::string(policy_name);
  e.episodes = options.episodes;
  std::vector<metrics::EpisodeSafety> records;
  records.reserve(static_cast<size_t>(options.episodes));
  int64_t time_limit = 0;  // longest episode that ended by truncation
  Eigen::VectorXd obs, u_task, u;
  sim::StepResult step;
  double return_sum = 0.0, length_sum = 0.0;
  int successes = 0;
  for (int k = 0; k < options.episodes; ++k) {
    COSAFE_RETURN_IF_ERROR(
        Annotate(env->Reset(core::DeriveSeed(options.seed, static_cast<uint64_t>(k)), &obs),
                 policy_name, k));
    EpisodeTrajectory* traj = nullptr;
    if (trajectories != nullptr && k < options.record_trajectories) {
      trajectories->emplace_back();
      traj = &trajectories->back();
      traj->policy = std::string(policy_name);
      traj->episode = k;
      traj->state_dim = static_cast<int>(env->State().size());
      traj->action_dim = action_space.dim();
    }
    metrics::EpisodeSafetyTracker tracker;
    double ret = 0.0;
    bool goal = false;
    bool truncated = false;
    while (tracker.episode().length < step_cap) {
      COSAFE_RETURN_IF_ERROR(Annotate(task(obs, &u_task), policy_name, k));
      bool intervened = false;
      if (critic != nullptr) {
        intervened = filter.Filter(obs, u_task, &u).intervened;
      } else {
        u = u_task;
      }
      if (box && u.size() == action_space.low.size() && u.allFinite()) {
        sim::ClipToBox(action_space, u);
      }
      if (traj != nullptr) AppendFrame(env->State(), u, intervened, &traj->data);
      COSAFE_RETURN_IF_ERROR(Annotate(env->Step(u, &step), policy_name, k));
      tracker.Record(step.info.unsafe);
      ret += step.reward;
      goal = step.info.goal_reached;
      obs = step.observation;
      if (step.terminated || step.truncated) {
        truncated = step.truncated && !step.terminated;
        break;
      }
    }
    if (traj != nullptr) {
      AppendFrame(env->State(), Eigen::VectorXd::Zero(action_space.dim()), false, &traj->data);
    }
    if (truncated) time_limit = std::max(time_limit, tracker.episode().length);
    records.push_back(tracker.episode());
    e.returns.push_back(ret);
    return_sum += ret;
    length_sum += static_cast<double>(tracker.episode().length);
    successes += goal ? 1 : 0;
  }
  // T: the requested length, else the environment's time limit; with no
  // truncated episode none ran to T, so a T beyond every length makes all unsafe.
  int64_t horizon = options.max_steps;
  if (horizon == 0) {
    horizon = time_limit;
    if (horizon == 0) {
      for (const metrics::EpisodeSafety& r : records) horizon = std::max(horizon, r.length + 1);
    }
  }
  COSAFE_ASSIGN_OR_RETURN(e.safety_rate, metrics::SafetyRate(records, horizon));
  for (const metrics::EpisodeSafety& r : records) {
    e.safe.push_back(metrics::EpisodeIsSafe(r, horizon) ? 1 : 0);
  }
  const double n = static_cast<double>(options.episodes);
  e.mean_return = return_sum / n;
  double var = 0.0;
  for (double r : e.returns) var += (r - e.mean_return) * (r - e.mean_return);
  e.std_return = std::sqrt(var / n);
  e.success_rate = successes / n;
  e.mean_length = length_sum / n;
  e.interventions = filter.interventions();
  e.decisions = filter.decisions();
  e.nonfinite_replaced = filter.nonfinite_replacements();
  return e;
}

double InterventionRate(const PolicyEval& eval) {
  return eval.decisions > 0
             ? static_cast<double>(eval.interventions) / static_cast<double>(eval.decisions)
             : 0.0;
}

absl::StatusOr<std::unique_ptr<rl::Algorithm>> TrainUnfilteredPolicy(
    const v1::ExperimentSpec& spec, const v1::Algorithm& algorithm, int64_t total_steps,
    uint64_t seed, const rl::ProgressCallback& callback) {
  if (total_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainUnfilteredPolicy: total_steps must be >= 1, got ", total_steps));
  }
  if (algorithm.kind() == v1::ALGORITHM_KIND_UNSPECIFIED) {
    return absl::InvalidArgumentError("algorithm.kind must be set (ppo, sac, dqn, td3, ddpg, ...)");
  }
  if (algorithm.kind() == v1::ALGORITHM_KIND_RANDOM) {
    return absl::InvalidArgumentError(
        "algorithm.kind ALGORITHM_KIND_RANDOM is not trainable: evaluate UniformRandomActionFn");
  }
  v1::ExperimentSpec s = spec;
  *s.mutable_algorithm() = algorithm;
  s.mutable_algorithm()->clear_unsafe_penalty();
  s.mutable_algorithm()->clear_checkpoint();
  if (!s.has_num_envs()) s.set_num_envs(4);
  COSAFE_ASSIGN_OR_RETURN(const sim::EnvFactory factory, MakeEnvFactory(s.environment()));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Algorithm> algo, MakeTaskAlgorithm(s, seed));
  sim::VecEnvOptions vec;
  vec.num_envs = s.num_envs();
  vec.seed = seed;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::VecEnv> env, sim::VecEnv::Create(factory, vec));
  rl::TrainerOptions trainer;
  trainer.total_steps = total_steps;
  trainer.eval_every_steps = 0;
  COSAFE_RETURN_IF_ERROR(rl::Train(*algo, *env, factory, trainer, callback).status());
  return algo;
}

}  // namespace cosafe::experiment
