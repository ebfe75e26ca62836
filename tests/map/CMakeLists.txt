bubble_add_test(test_map
  SOURCES test_occupancy_grid.cpp test_astar.cpp test_octomap_io.cpp
  LINK bubble::map)

bubble_add_test(test_map_io SOURCES test_pointcloud_io.cpp LINK bubble::map)

# libFuzzer targets for the file parsers (clang only): -DBUBBLE_BUILD_FUZZERS=ON.
if(BUBBLE_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
bubble_add_test(test_map_astar SOURCES test_astar_batch.cpp LINK bubble::map)
# Session-5 castRay / PathPlanner fast paths against the frozen session-4 code
# (the PathPlanner copy lives with its benchmark).
bubble_add_test(test_map_fast_paths
  SOURCES test_fast_paths.cpp ${PROJECT_SOURCE_DIR}/benchmarks/map/astar_s4_baseline.cpp
  LINK bubble::map)
