bubble_add_benchmark(bench_viewpoint SOURCES bench_viewpoint.cpp LINK bubble::viewpoint)
target_include_directories(bench_viewpoint PRIVATE ${PROJECT_SOURCE_DIR}/tests/viewpoint)
# The sampling generator vs its frozen session-6 baseline (same run, same output checked).
bubble_add_benchmark(bench_sampling_viewpoint SOURCES bench_sampling_viewpoint.cpp sampling_baseline.cpp LINK bubble::viewpoint)
target_include_directories(bench_sampling_viewpoint PRIVATE ${PROJECT_SOURCE_DIR}/tests/viewpoint)
# Region-level reuse on and off on the same map states: a recorded bubble_sim
# trajectory replayed open loop through two explorers (see the source).
bubble_add_benchmark(bench_reuse_replay SOURCES bench_reuse_replay.cpp LINK bubble::explorer bubble::sim)
