bubble_add_component(viewpoint
  SOURCES common.cpp sphere_viewpoint_generator.cpp sampling_viewpoint_generator.cpp viewpoint_reuse.cpp
  DEPENDS kdtree map frontier)
