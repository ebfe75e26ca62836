bubble_add_benchmark(bench_map_integrate SOURCES bench_integrate.cpp LINK bubble::map)
bubble_add_benchmark(bench_map_astar SOURCES bench_astar.cpp LINK bubble::map)
bubble_add_benchmark(bench_frontier SOURCES bench_frontier.cpp LINK bubble::frontier)
bubble_add_benchmark(bench_map_astar_s5 SOURCES bench_astar_s5.cpp astar_s4_baseline.cpp LINK bubble::map)
