# libs/rl: RL algorithms (PPO, SAC, SAC-Lagrangian, TD3, DDPG, DQN), buffers,
# the shared Algorithm interface, evaluation and the in-process trainer.
file(GLOB COSAFE_RL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
cosafe_library(rl
  SOURCES ${COSAFE_RL_SOURCES}
  DEPS cosafe::nn cosafe::sim cosafe::core Eigen3::Eigen absl::status absl::statusor absl::strings)
# Same Eigen stack-allocation limit as libs/nn (see libs/nn/CMakeLists.txt),
# so the steady-state updates stay allocation-free for 256-wide layers.
target_compile_definitions(cosafe_rl PRIVATE EIGEN_STACK_ALLOCATION_LIMIT=1048576)
