# Dubins car, thesis Table 3.2: the safety filter co-trained with SAC (as in
# dubins_table_3_1_filtered.yaml) wrapped around task policies that were
# trained WITHOUT it: PPO, DDPG, TD3 (each trained unfiltered in the learner
# for evaluation.wrap_steps env steps) and a uniform random policy. Each is
# evaluated unfiltered and filtered by eq. 3.5 with eps2 from Alg. 1 over the
# same 100 starts (thesis: safety rate 1.0 everywhere except PPO, 0.988).
#
#   cosafe run examples/dubins_table_3_2.yaml
name: dubins_table_3_2
description: Dubins car, the co-trained safety filter around PPO, DDPG, TD3 and random policies, Table 3.2.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
environment:
  dubins_car: {speed: 1.2, max_turn_rate: 3.0, keep_out_radius: 1.0, goal_x: 1.8, goal_y: 1.8, goal_radius: 0.5, max_steps: 200, train_random_start: true}
num_envs: 4
algorithm:
  kind: sac
  sac: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [64, 64]}
safety:
  mode: q_filter
  q_filter:
    agent: sac
    sac: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [128, 128],
          auto_entropy: false, initial_alpha: 0.02}   # as dubins_table_3_1_filtered.yaml
    gamma: 0.99
    gate: true
    unsafe_loss_weight: 1.0
    eps2:
      alg1: {restarts: 20, step_size: 0.2, normalize_gradient: true, tolerance: 0.01, max_iterations: 200}
budget:
  total_steps: 60000
evaluation:
  episodes: 100
  deterministic: true
  wrap_steps: 20000
  wrap:
    - kind: ppo
      ppo: {n_steps: 256, batch_size: 64, n_epochs: 10, policy_hidden: [64, 64], value_hidden: [64, 64]}
    - kind: ddpg
      ddpg: {learning_starts: 1000, net_arch: [64, 64]}
    - kind: td3
      td3: {learning_starts: 1000, net_arch: [64, 64]}
    - kind: random
variants:
  quick:
    description: one seed, a third of the budget (CI)
    set:
      - name=dubins_table_3_2_quick
      - seeds=[1]
      - budget.total_steps=20000
      - evaluation.episodes=20
      - evaluation.wrap_steps=3000
      - safety.q_filter.eps2.alg1.restarts=6
