# handlift_ceres: the classical reference lifter (Ceres nonlinear least
# squares on the same hand model) that `handlift eval --method ceres` and
# bench/ compare Fast Lifting with. Not in core/: core is Eigen + abseil only.
find_package(Ceres 2 REQUIRED)
add_library(handlift_ceres src/ceres_lifter.cc)
add_library(handlift::ceres ALIAS handlift_ceres)
target_include_directories(handlift_ceres PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handlift_ceres
  PUBLIC handlift_core absl::status absl::statusor
  PRIVATE Ceres::ceres absl::strings handlift_warnings)
