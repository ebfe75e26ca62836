bubble_add_component(explorer
  SOURCES explorer.cpp planner.cpp
  DEPENDS core kdtree atsp map frontier viewpoint trajectory)
