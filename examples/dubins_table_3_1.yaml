# Dubins car, thesis Table 3.1: the Filtered policy row (a SAC task agent
# co-trained with a SAC safety agent; eps2 from Alg. 1; thesis: 67.38).
# 10 seeds x 100 evaluation episodes; safety rate = fraction of episodes that
# reach T = 200 without entering the unsafe set.
#
# The other rows are the same file with overrides (an override replaces the
# whole field it names):
#   Unconstrained SAC:  --set 'safety={mode: none}' --set sweep.eps2=[]
#   Reward Penalty:     ... as above ... --set algorithm.unsafe_penalty=-100
#   LR:                 ... --set 'algorithm={kind: sac_lagrangian, sac_lagrangian: {cost_limit: 0.01}}'
#   Recovery RL [47]:   ... --set 'algorithm={kind: recovery_rl, recovery_rl: {eps_risk: 0.3}}'
name: dubins_table_3_1_filtered
description: Dubins car, Filtered policy (SAC task + SAC safety filter), Table 3.1.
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

algorithm:
  kind: sac
  sac:
    learning_starts: 1000
    net_arch: [256, 256]

safety:
  mode: q_filter
  q_filter:
    agent: sac
    sac:
      learning_starts: 1000
      net_arch: [256, 256]
    gamma: 0.99
    gate: true
    unsafe_loss_weight: 1.0
    eps2:
      alg1: {restarts: 20, step_size: 0.05, tolerance: 0.01, max_iterations: 100}

budget:
  total_steps: 50000

evaluation:
  episodes: 100
  deterministic: true
  unfiltered_baseline: true

sweep:                    # Fig. 3.5: return and safety rate against eps2
  eps2: [0, 20, 40, 60, 67.38, 80, 100]
  include_alg1: true

output:
  report: true

variants:
  quick:
    description: 2 seeds, short budget (CI)
    set:
      - seeds=[0, 1]
      - budget.total_steps=5000
      - evaluation.episodes=20
      - sweep.eps2=[]
