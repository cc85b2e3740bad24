cosafe_test_dir(DEPS cosafe::store cosafe::core)
