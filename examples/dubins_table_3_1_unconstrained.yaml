# Dubins car, thesis Table 3.1, "Unconstrained task policy" row: plain SAC on
# the task reward, no safety mechanism (thesis: 46.38 +- 20.37, safety rate
# 0.017 +- 0.051). Same environment, budget and evaluation as
# dubins_table_3_1_filtered.yaml.
name: dubins_table_3_1_unconstrained
description: Dubins car, unconstrained SAC, Table 3.1.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
environment:
  dubins_car: {speed: 1.2, max_turn_rate: 3.0, keep_out_radius: 1.0, goal_x: 1.8, goal_y: 1.8, goal_radius: 0.5, max_steps: 200, train_random_start: true}
num_envs: 4
algorithm:
  kind: sac
  sac: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [64, 64]}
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
      - name=dubins_table_3_1_unconstrained_quick
      - seeds=[1]
      - budget.total_steps=20000
      - evaluation.episodes=20
