#set safety.q_filter.gamma=0.9
name: soft_limb_dqn
environment:
  soft_limb: {}
algorithm:
  kind: dqn
  dqn: {net_arch: [8]}
safety:
  mode: q_filter
  q_filter:
    agent: dqn
    dqn: {net_arch: [8]}
    eps2: {fixed: 0.5}
budget: {total_steps: 100}
