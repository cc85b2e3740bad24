add_subdirectory(libs)
