# baseline_s2/: the session-2 solver in namespace bubble::atsp_s2, the named
# baseline of BM_OpenSeedsVsBaseline (same-run comparison).
bubble_add_benchmark(bench_atsp SOURCES bench_atsp.cpp baseline_s2/atsp_s2.cpp LINK bubble::atsp)
target_include_directories(bench_atsp PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
