# Dubins car, thesis Table 3.1, the safe-RL baseline of [47] (Recovery RL;
# the thesis's table calls its row RSPO: 13.37 +- 4.61, safety rate 0.855 +-
# 0.138). A task SAC agent and a recovery SAC agent trained on the risk
# reward -c(x') with gamma_risk, so its critic is -Q_risk; the recovery
# policy takes over whenever Q_risk(x, pi_task(x)) > eps_risk, while training
# and at evaluation (q_filter_recipe.h). Same environment, budget and
# evaluation as dubins_table_3_1_filtered.yaml.
name: dubins_table_3_1_recovery_rl
description: Dubins car, Recovery RL (task + recovery SAC, risk critic), Table 3.1.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
environment:
  dubins_car: {speed: 1.2, max_turn_rate: 3.0, keep_out_radius: 1.0, goal_x: 1.8, goal_y: 1.8, goal_radius: 0.5, max_steps: 200, train_random_start: true}
num_envs: 4
algorithm:
  kind: recovery_rl
  recovery_rl:
    task: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [64, 64]}
    recovery: {learning_starts: 1000, batch_size: 256, gradient_steps: 2, net_arch: [128, 128]}
    eps_risk: 0.3
    gamma_risk: 0.95   # a violation 20 steps ahead still counts 0.36 > eps_risk: time to turn away (0.8 switched too late, docs/RESULTS.md)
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
      - name=dubins_table_3_1_recovery_rl_quick
      - seeds=[1]
      - budget.total_steps=20000
      - evaluation.episodes=20
