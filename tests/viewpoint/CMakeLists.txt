bubble_add_test(test_viewpoint
  SOURCES test_sphere_viewpoint.cpp test_sampling_viewpoint.cpp test_view_test.cpp
  LINK bubble::viewpoint)
# test_view_test.cpp checks the internal ViewTest against SensorModel.
target_include_directories(test_viewpoint PRIVATE ${PROJECT_SOURCE_DIR}/src/viewpoint)
