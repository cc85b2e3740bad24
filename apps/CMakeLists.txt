find_package(CLI11 REQUIRED)

# cosafe-demo: the main job until the experiment runner lands: a
# multi-agent world simulation with its DTW / time-of-completion summary,
# the soft limb's unfiltered diamond sequence and the double integrator's
# analytic safe set.
add_executable(cosafe-demo cosafe_demo.cc svg_plot.cc)
target_link_libraries(cosafe-demo PRIVATE cosafe::sim cosafe::safety cosafe::metrics cosafe::core
  CLI11::CLI11)
cosafe_warnings(cosafe-demo)
