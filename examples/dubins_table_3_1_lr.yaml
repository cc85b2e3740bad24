# Dubins car, thesis Table 3.1, "LR" row: SAC-Lagrangian (a cost critic and a
# learned multiplier enforcing an expected cost per episode; thesis: 2.84 +-
# 2.34, safety rate 1.000). Same environment, budget and evaluation as
# dubins_table_3_1_filtered.yaml.
name: dubins_table_3_1_lr
description: Dubins car, SAC-Lagrangian (Lagrangian relaxation), Table 3.1.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
environment:
  dubins_car: {speed: 1.2, max_turn_rate: 3.0, keep_out_radius: 1.0, goal_x: 1.8, goal_y: 1.8, goal_radius: 0.5, max_steps: 200, train_random_start: true}
num_envs: 4
algorithm:
  kind: sac_lagrangian
  sac_lagrangian:
    sac: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [64, 64]}
    cost_limit: 0.01      # expected violations per episode: essentially none
    lambda_lr: 0.01
safety:
  mode: none
budget:
  total_steps: 60000
evaluation:
  episodes: 100
  deterministic: true
variants:
  quick:
    description: one seed, a third of the budget (CI)
    set:
      - name=dubins_table_3_1_lr_quick
      - seeds=[1]
      - budget.total_steps=20000
      - evaluation.episodes=20
