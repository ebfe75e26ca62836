# Under ASan+UBSan it took 58-149 s in the local CI runs (25 s in Release);
# the default 300 s left too little margin on a loaded 2-core machine.
bubble_add_test(test_viewpoint
  SOURCES test_sphere_viewpoint.cpp test_sampling_viewpoint.cpp test_view_test.cpp
  LINK bubble::viewpoint
  TIMEOUT 600)
# test_view_test.cpp checks the internal ViewTest against SensorModel.
target_include_directories(test_viewpoint PRIVATE ${PROJECT_SOURCE_DIR}/src/viewpoint)
