# Tests read the experiment files of examples/ and write scratch files.
add_compile_definitions(COSAFE_EXAMPLES_DIR="${PROJECT_SOURCE_DIR}/examples")
cosafe_test_dir(DEPS cosafe::experiment cosafe::rl cosafe::nn cosafe::sim cosafe::safety cosafe::metrics cosafe::proto cosafe::core)
