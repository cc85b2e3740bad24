# Load test of the distributed pipeline (issue 9, system_cluster_load_system_test):
# 8 env-sims x 64 double integrators (num_envs 512 split over 8 processes)
# feeding one learner. SAC explores uniformly for the whole budget
# (learning_starts = total_steps), so what is measured is the pipeline itself
# (observations -> policy server -> safety filter -> env-sim -> transitions ->
# learner's joiner and replay buffer), not gradient steps. The test sets
# budget.total_steps for about 60 s of stepping.
name: load_eight_env_sims
description: 8 env-sims x 64 envs feeding one learner over reliable DDS; random exploration only.
seeds: [1]
environment:
  double_integrator: {dt: 0.05, max_steps: 200, max_acceleration: 2.0, goal_position: 1.8}
num_envs: 512
algorithm:
  kind: sac
  sac: {learning_starts: 10000000, buffer_size: 1000000, batch_size: 64, gradient_steps: 1, net_arch: [16, 16]}
safety:
  mode: none
budget:
  total_steps: 1000000
evaluation:
  episodes: 4
  deterministic: true
