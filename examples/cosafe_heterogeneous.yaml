# Co-safe PPO, 4 heterogeneous agents: as cosafe_4agents.yaml, but the
# agents also differ in their acceleration bound. Every episode draws per
# agent D_s_i ~ U[2, 5] m, alpha_i ~ U[0.1, 1] and a_max_i ~ U[1, 3] m/s^2
# (its per-axis action box and the braking a_max of its CBF model; the ego
# too, its action clipped to its own a_max_0). Beyond the thesis, whose
# agents share one a_max (ch. 2 randomises D_s and alpha only); no thesis
# figure to compare with. a_max = 3 is the upper end of the range, so the
# ego's action space Box(+-3) covers every draw.
#
#   cosafe run examples/cosafe_heterogeneous.yaml                 # full: 10M steps
#   cosafe run examples/cosafe_heterogeneous.yaml --variant quick # CI budget
name: cosafe_heterogeneous
description: Co-safe PPO ego among 4 PD-CBF agents with per-agent a_max and D_s, known alpha, two-stage curriculum.
seeds: [0]

environment:
  multi_agent:
    num_agents: 4         # N, ego included
    field_size: 20.0      # m
    dt: 0.05
    max_steps: 400
    a_max: 3.0            # action space; the largest a_max_i
    a_max_min: 1.0        # a_max_i ~ U[1, 3] m/s^2 (beyond the thesis)
    a_max_max: 3.0
    d_s_min: 2.0          # D_s ~ U[2, 5] m
    d_s_max: 5.0
    alpha_min: 0.1        # alpha ~ U[0.1, 1]
    alpha_max: 1.0
    num_observed: -1      # m = N - 1
    frame_stack: 3        # n
    co_safe_epsilon: 0.1
    alpha_source: known

num_envs: 8

algorithm:
  kind: ppo
  ppo:
    n_steps: 1024
    batch_size: 256
    policy_hidden: [256, 256, 256]
    value_hidden: [256, 256, 256]

safety:
  mode: cbf_qp            # the ego's own CBF-QP
  cbf_qp:
    apply: evaluation     # unfiltered during training (§2.4.5)

budget:
  stages:
    - name: goal_reaching
      total_steps: 5000000
      lambda_progress: 1.0
      use_safety_rewards: false
    - name: co_safe
      total_steps: 5000000
      lambda_progress: 10.0
      use_safety_rewards: true

evaluation:
  episodes: 20            # random trials
  deterministic: true
  seeds: [1000]
  solo_reference: true

output:
  report: true
  trajectories: 20

variants:
  quick:
    description: CI budget (about a minute on one core)
    set:
      - name=cosafe_heterogeneous_quick
      - budget.stages[0].total_steps=2000000
      - budget.stages[1].total_steps=2000000
      - algorithm.ppo.policy_hidden=[64, 64]
      - algorithm.ppo.value_hidden=[64, 64]
      - evaluation.episodes=20
