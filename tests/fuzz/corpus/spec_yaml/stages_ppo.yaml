name: stages_ppo
environment:
  dubins_car: {}
algorithm:
  kind: ALGORITHM_KIND_PPO
  ppo: {n_steps: 64, batch_size: 32, policy_hidden: [16], value_hidden: [16]}
budget:
  stages:
    - {name: warmup, total_steps: 256}
    - {name: train, total_steps: 512}
evaluation: {episodes: 2}
output: {report: false}
