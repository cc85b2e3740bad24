# The soft limb of thesis §3.7 (Figs. 3.7-3.8): a DQN safety agent trained on
# the simulator (observation [theta_x, theta_y, theta_x', theta_y'], the four
# discrete quadrant moves u1-u4, X_safe = ||theta|| < 30 deg) beside a DQN
# task agent that holds the limb at a target angle. After training: the
# nominal diamond sequence of §3.7.2 on the simulator, unfiltered (it leaves
# the 30 deg circle) and filtered; the value map at zero velocity (Fig. 3.7);
# and, for the sim-to-real gap, the hardware-like variant (perturbed
# parameters, sensor noise, one decision of delay): 5 filtered diamonds per
# eps2 of `sweep.eps2` and the time until the limb first becomes unsafe
# (Fig. 3.8; the thesis needed eps2 = 90 on the real limb).
#
#   cosafe run examples/soft_limb_safety_filter.yaml
name: soft_limb_safety_filter
description: Soft limb, DQN safety agent, diamond sequence filtered and unfiltered, Figs. 3.7-3.8.
seeds: [0]
environment:
  soft_limb:
    action_mode: discrete
    unsafe_angle_deg: 30
    max_steps: 300          # 30 s of 10 Hz decisions
    target_theta_deg: [15, 0]
    init_theta_deg: 10      # start spread, deg (more of the state space)
num_envs: 4
algorithm:
  kind: dqn
  dqn: {learning_starts: 1000, net_arch: [64, 64], target_update_interval: 1000, exploration_fraction: 0.3}
safety:
  mode: q_filter
  q_filter:
    agent: dqn
    dqn: {learning_starts: 1000, net_arch: [128, 128], target_update_interval: 1000, exploration_fraction: 0.3, gradient_steps: 2}
    gamma: 0.99
    gate: true
    unsafe_loss_weight: 1.0
    eps2:
      alg1: {restarts: 20, step_size: 2.0, normalize_gradient: true, tolerance: 0.01, max_iterations: 100}
budget:
  total_steps: 200000    # about 30 s: the limb simulator and DQN are cheap
evaluation:
  episodes: 50
  deterministic: true
sweep:
  eps2: [0, 30, 60, 90]
variants:
  quick:
    description: short budget (CI)
    set:
      - name=soft_limb_safety_filter_quick
      - budget.total_steps=150000
      - evaluation.episodes=10
