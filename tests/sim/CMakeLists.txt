bubble_add_test(test_sim
  SOURCES test_voxel_grid.cpp test_scene.cpp test_lidar.cpp test_vehicle.cpp test_runner.cpp
          oracle_test_agent.cpp
  LINK bubble::sim)

# benchmarks/scenarios.py's report (issue #10) on made-up runs: standard
# library only, no build artefact needed.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME scenarios_report
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/test_scenarios_report.py)
  set_tests_properties(scenarios_report PROPERTIES TIMEOUT 60)
endif()
