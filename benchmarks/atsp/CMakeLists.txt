# baseline_s2/: the session-2 solver in namespace bubble::atsp_s2, the named
# baseline of BM_OpenSeedsVsBaseline; baseline_s4/: the session-4 solver in
# namespace bubble::atsp_s4, the baseline of BM_OpenReplanningVsSession4
# (same-run comparisons).
bubble_add_benchmark(bench_atsp SOURCES bench_atsp.cpp baseline_s2/atsp_s2.cpp
                     baseline_s4/atsp_s4.cpp LINK bubble::atsp)
target_include_directories(bench_atsp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
# Best-known reference costs are cached here (computing them takes minutes).
target_compile_definitions(bench_atsp PRIVATE BUBBLE_ATSP_BENCH_CACHE_DIR="${CMAKE_CURRENT_BINARY_DIR}")
