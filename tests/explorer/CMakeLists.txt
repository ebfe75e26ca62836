# Under ASan+UBSan it takes ~140 s on an idle 2-core machine and passed 300 s
# on a loaded one (session 14's CI run beside two simulations): 900 s.
bubble_add_test(test_explorer
  SOURCES test_explorer.cpp test_failed_plan.cpp
  LINK bubble::explorer bubble::sim
  TIMEOUT 900)
target_include_directories(test_explorer PRIVATE ${PROJECT_SOURCE_DIR}/examples)

# Closed-loop runs of all three strategies on two small scenes: ~2-4 min in
# Release on the shared 2-core machine, far too slow under ASan+UBSan.
bubble_add_test(test_explorer_closed_loop
  SOURCES test_closed_loop.cpp
  LINK bubble::explorer bubble::sim
  LABELS no_sanitizer
  TIMEOUT 900)
target_include_directories(test_explorer_closed_loop PRIVATE ${PROJECT_SOURCE_DIR}/examples)
