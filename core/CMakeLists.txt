# handlift_core: the hand model, lookup tables, lifter, calibrator, synth.
# Eigen + abseil only: no RPC, no file I/O, no threads of its own.
file(GLOB HANDLIFT_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
add_library(handlift_core ${HANDLIFT_CORE_SOURCES})
add_library(handlift::core ALIAS handlift_core)
target_include_directories(handlift_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(handlift_core
  PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings absl::span
         absl::synchronization
  PRIVATE handlift_warnings)
