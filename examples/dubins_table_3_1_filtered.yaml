# Dubins car, thesis Table 3.1, "Filtered policy" row, and Fig. 3.5.
#
# A SAC task agent co-trained with a SAC safety agent (r_safe of eq. 3.3,
# gated buffer of §3.5.1, the unsafe-state loss of eq. 3.6) on the same
# rollouts; eps2 from Alg. 1 (20 restarts); pi_filter (eq. 3.5) evaluated over
# 100 episodes from the env's start square; then the eps2 sweep of Fig. 3.5.
# The other rows of Table 3.1 are dubins_table_3_1_{unconstrained,
# reward_penalty,lr,recovery_rl}.yaml; tools/run_table_3_1 runs all five and
# `cosafe report --chapter 3` builds the table.
#
#   cosafe run examples/dubins_table_3_1_filtered.yaml
#   cosafe run examples/dubins_table_3_1_filtered.yaml --variant quick
name: dubins_table_3_1_filtered
description: Dubins car, Filtered policy (SAC task + SAC safety filter), Table 3.1 and Fig. 3.5.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]

environment:
  dubins_car:
    speed: 1.2            # m/s, constant
    max_turn_rate: 3.0    # rad/s
    keep_out_radius: 1.0  # m, the disc the straight path crosses
    goal_x: 1.8
    goal_y: 1.8
    goal_radius: 0.5
    max_steps: 200
    train_random_start: true   # training starts anywhere in X_safe; evaluation in the start square

num_envs: 4

algorithm:
  kind: sac
  sac:
    learning_starts: 1000
    batch_size: 256
    gradient_steps: 2
    net_arch: [64, 64]

safety:
  mode: q_filter
  q_filter:
    agent: sac
    sac:
      learning_starts: 1000
      batch_size: 256
      gradient_steps: 2   # one update per two transitions (4 was slower and no better, docs/RESULTS.md)
      net_arch: [128, 128]
      auto_entropy: false # a near-hard Q_safe: SAC's soft Q subtracts alpha log pi per step, which
      initial_alpha: 0.02 # pushed V_safe below 0 on the whole Dubins arena (docs/RESULTS.md)
    gamma: 0.99
    gate: true
    unsafe_loss_weight: 1.0
    eps2:
      alg1: {restarts: 20, step_size: 0.2, normalize_gradient: true, tolerance: 0.01, max_iterations: 200}
    apply: evaluation

budget:
  total_steps: 60000

evaluation:
  episodes: 100
  deterministic: true
  unfiltered_baseline: true

sweep:                    # Fig. 3.5: return and safety rate against eps2
  eps2: [-20, 0, 10, 20, 30, 40, 50, 60, 80]
  include_alg1: true

output:
  report: true

variants:
  quick:
    description: one seed, the full budget (CI, about 90 s)
    set:
      - name=dubins_table_3_1_filtered_quick
      - seeds=[1]
      - evaluation.episodes=50
      - sweep.eps2=[0, 20, 40]
      - safety.q_filter.eps2.alg1.restarts=10
