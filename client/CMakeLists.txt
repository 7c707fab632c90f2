add_subdirectory(graspctl)
add_subdirectory(python)
