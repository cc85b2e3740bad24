add_subdirectory(core)
add_subdirectory(safety)
add_subdirectory(sim)
add_subdirectory(metrics)
