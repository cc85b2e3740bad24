# Co-safe PPO, 2 agents (thesis ch. 2, Figs. 2.6(b)/2.8): the ego observes
# its neighbour's h_j and alpha_j and is trained with the two-stage
# curriculum: goal reaching only (lambda_1 = 1), then all rewards
# (lambda_1 = 10), 5M steps per stage. At evaluation the ego's actions pass
# its own CBF-QP (so baseline and co-safe egos are equally safe); DTW and
# time of completion against each agent's solo path over 20 random trials.
#
# Baseline (Fig. 2.6(a)): the ego policy at the end of the goal-reaching
# stage (evaluation.baseline_stage 0), evaluated on the same trials, also
# through its CBF-QP (libs/experiment/co_safe_recipe.h).
# Estimated decay rates (eq. 2.1): --set environment.multi_agent.alpha_source=estimated
#
#   cosafe run examples/cosafe_2agents.yaml                 # full: 10M steps
#   cosafe run examples/cosafe_2agents.yaml --variant quick # CI budget
name: cosafe_2agents
description: Co-safe PPO ego among 2 PD-CBF agents, known alpha, two-stage curriculum.
seeds: [0]

environment:
  multi_agent:
    num_agents: 2         # N, ego included
    field_size: 20.0      # m
    dt: 0.05
    max_steps: 400
    a_max: 2.0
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
      - name=cosafe_2agents_quick
      - budget.stages[0].total_steps=2000000
      - budget.stages[1].total_steps=2000000
      - algorithm.ppo.policy_hidden=[64, 64]
      - algorithm.ppo.value_hidden=[64, 64]
      - evaluation.episodes=20
