cosafe_test_dir(DEPS cosafe::rl cosafe::nn cosafe::sim cosafe::safety cosafe::metrics cosafe::core)
