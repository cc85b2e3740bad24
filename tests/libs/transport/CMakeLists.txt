cosafe_test_dir(DEPS cosafe::transport cosafe::core)
