cosafe_test_dir(DEPS cosafe::nn cosafe::core)
