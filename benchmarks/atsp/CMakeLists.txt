bubble_add_benchmark(bench_atsp SOURCES bench_atsp.cpp LINK bubble::atsp)
# Best-known reference costs are cached here (computing them takes minutes).
target_compile_definitions(bench_atsp PRIVATE BUBBLE_ATSP_BENCH_CACHE_DIR="${CMAKE_CURRENT_BINARY_DIR}")
target_include_directories(bench_atsp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
