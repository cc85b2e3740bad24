cosafe_test_dir(DEPS cosafe::sim cosafe::safety cosafe::metrics cosafe::core)
