// The trainer: progress callbacks with sane numbers, periodic evaluation,
// option validation, and a checkpoint that reloads to identical actions.
#include "libs/rl/trainer.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/rl/evaluate.h"
#include "libs/rl/ppo.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {
namespace {

using ::testing::HasSubstr;

sim::EnvFactory DiFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::DoubleIntegrator1D::Create({});
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(env).value());
  };
}

PpoOptions SmallPpo() {
  PpoOptions o;
  o.n_steps = 64;
  o.batch_size = 64;
  o.n_epochs = 2;
  o.seed = 3;
  o.normalize_observations = true;
  return o;
}

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          (name + "_" + std::to_string(::getpid()) + ".ckpt"))
      .string();
}

TEST(TrainerTest, ValidatesOptions) {
  TrainerOptions o;
  o.total_steps = 0;
  EXPECT_THAT(std::string(ValidateTrainerOptions(o).message()), HasSubstr("total_steps"));
  o = {};
  o.eval_every_steps = -1;
  EXPECT_THAT(std::string(ValidateTrainerOptions(o).message()), HasSubstr("eval_every_steps"));
  o = {};
  o.eval_episodes = 0;
  EXPECT_THAT(std::string(ValidateTrainerOptions(o).message()), HasSubstr("eval_episodes"));
  o = {};
  o.checkpoint_every_steps = 10;
  EXPECT_THAT(std::string(ValidateTrainerOptions(o).message()), HasSubstr("checkpoint_path"));
}

TEST(TrainerTest, ReportsProgressEvaluatesAndCheckpoints) {
  auto env = sim::VecEnv::Create(DiFactory(), {2, 11}).value();
  auto ppo = Ppo::Create(env->observation_space(), env->action_space(), SmallPpo()).value();
  const std::string path = TempPath("trainer_test");
  TrainerOptions to;
  to.total_steps = 1280;  // 10 rollouts of 2 x 64
  to.eval_every_steps = 512;
  to.eval_episodes = 3;
  to.checkpoint_path = path;
  to.checkpoint_every_steps = 256;
  std::vector<TrainProgress> reports;
  auto final = Train(*ppo, *env, DiFactory(), to,
                     [&](const TrainProgress& p) { reports.push_back(p); });
  ASSERT_TRUE(final.ok()) << final.status();

  ASSERT_EQ(reports.size(), 10u);  // progress_every_steps = 0: after every Step
  int evaluations = 0;
  for (size_t k = 0; k < reports.size(); ++k) {
    const TrainProgress& p = reports[k];
    EXPECT_EQ(p.steps, static_cast<int64_t>(k + 1) * 128);
    EXPECT_EQ(p.total_steps, 1280);
    EXPECT_GT(p.steps_per_second, 0.0);
    EXPECT_EQ(p.final, k + 1 == reports.size());
    if (k > 0) {
      EXPECT_GE(p.episodes, reports[k - 1].episodes);
    }
    if (p.episodes > 0) {
      EXPECT_TRUE(std::isfinite(p.mean_return));
      EXPECT_GT(p.mean_length, 0.0);
      EXPECT_LE(p.mean_length, 200.0);
      EXPECT_GE(p.mean_cost, 0.0);
      EXPECT_GE(p.success_rate, 0.0);
      EXPECT_LE(p.unsafe_rate, 1.0);
    } else {
      EXPECT_TRUE(std::isnan(p.mean_return));
    }
    if (p.evaluated_now) {
      ++evaluations;
      EXPECT_EQ(p.eval_steps, p.steps);
      EXPECT_TRUE(std::isfinite(p.eval_mean_return));
      EXPECT_GT(p.eval_mean_length, 0.0);
      EXPECT_GE(p.eval_safety_rate, 0.0);
      EXPECT_LE(p.eval_success_rate, 1.0);
    }
    bool has_kl = false;
    for (const Metric& m : p.metrics) has_kl = has_kl || m.name == "approx_kl";
    EXPECT_TRUE(has_kl);
  }
  // Evaluations at 512 (crossed at 640), 1024 (crossed at 1152), and the final one.
  EXPECT_EQ(evaluations, 3);
  EXPECT_GT(final->episodes, 0);  // 640 steps per instance > T = 200
  EXPECT_EQ(final->steps, 1280);

  // The final checkpoint reloads into a differently seeded PPO with
  // bit-identical actions.
  ASSERT_TRUE(std::filesystem::exists(path));
  PpoOptions other = SmallPpo();
  other.seed = 1234;
  auto fresh = Ppo::Create(env->observation_space(), env->action_space(), other).value();
  ASSERT_TRUE(LoadAlgorithmCheckpoint(path, fresh.get()).ok());
  Eigen::MatrixXd x = Eigen::MatrixXd::Random(3, 32), a1, a2;
  ASSERT_TRUE(ppo->Act(x, true, &a1).ok());
  ASSERT_TRUE(fresh->Act(x, true, &a2).ok());
  EXPECT_EQ(a1, a2);
  // Evaluations of both agree exactly too.
  EvalOptions eo;
  eo.episodes = 2;
  auto r1 = Evaluate(*ppo, DiFactory(), eo);
  auto r2 = Evaluate(*fresh, DiFactory(), eo);
  ASSERT_TRUE(r1.ok() && r2.ok());
  EXPECT_EQ(r1->mean_return, r2->mean_return);

  // A corrupted checkpoint is refused and leaves the algorithm unchanged.
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(40);
    f.put('\x7f');
  }
  EXPECT_FALSE(LoadAlgorithmCheckpoint(path, fresh.get()).ok());
  ASSERT_TRUE(fresh->Act(x, true, &a2).ok());
  EXPECT_EQ(a1, a2);
  std::filesystem::remove(path);
}

TEST(TrainerTest, EvaluationNeedsAFactory) {
  auto env = sim::VecEnv::Create(DiFactory(), {1, 0}).value();
  auto ppo = Ppo::Create(env->observation_space(), env->action_space(), SmallPpo()).value();
  TrainerOptions to;
  to.total_steps = 64;
  to.eval_every_steps = 64;
  EXPECT_EQ(Train(*ppo, *env, nullptr, to, nullptr).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(EvaluateTest, IsReproducibleAndCountsEpisodes) {
  auto ppo = Ppo::Create(sim::DoubleIntegrator1D::Create({}).value()->observation_space(),
                         sim::DoubleIntegrator1D::Create({}).value()->action_space(), SmallPpo())
                 .value();
  EvalOptions eo;
  eo.episodes = 4;
  eo.seed = 9;
  auto a = Evaluate(*ppo, DiFactory(), eo);
  auto b = Evaluate(*ppo, DiFactory(), eo);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->episodes, 4);
  EXPECT_EQ(a->records.size(), 4u);
  EXPECT_EQ(a->final_states.size(), 4u);
  EXPECT_EQ(a->mean_return, b->mean_return);
  double len = 0;
  for (const EpisodeRecord& r : a->records) len += static_cast<double>(r.length);
  EXPECT_DOUBLE_EQ(a->mean_length, len / 4);
  eo.episodes = 0;
  EXPECT_EQ(Evaluate(*ppo, DiFactory(), eo).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace cosafe::rl
