add_subdirectory(web)
add_subdirectory(graspctl)
add_subdirectory(python)
