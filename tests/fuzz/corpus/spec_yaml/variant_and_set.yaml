#variant quick
#set algorithm.sac.net_arch=[8, 8]
name: variant_and_set
seeds: [1, 2]
environment:
  double_integrator: {dt: 0.05, max_steps: 200}
num_envs: 2
algorithm:
  kind: sac
  sac: {learning_rate: 3.0e-4, batch_size: 64, net_arch: [64, 64]}
budget: {total_steps: 1_000}
evaluation: {episodes: 10, deterministic: yes}
variants:
  quick:
    description: fewer steps
    set:
      - budget.total_steps=1e3
      - seeds=[1]
