# The handlift CLI (docs/cli.md). handlift_tools_lib holds everything but
# main() so that tests can reach the evaluation code directly.
handlift_unoptimised_when_sanitized()
add_library(handlift_tools_lib STATIC
  src/flags.cc
  src/common.cc
  src/eval.cc
  src/lift_command.cc
  src/fit_command.cc
  src/calibrate_command.cc
  src/synth_command.cc
  src/eval_command.cc
  src/project_command.cc)
target_include_directories(handlift_tools_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
find_package(Threads REQUIRED)
target_link_libraries(handlift_tools_lib
  PUBLIC handlift_core handlift_io absl::status absl::statusor absl::strings absl::str_format
         Threads::Threads
  PRIVATE handlift_ceres handlift_warnings)

add_executable(handlift src/main.cc)
target_link_libraries(handlift PRIVATE handlift_tools_lib handlift_warnings)
install(TARGETS handlift RUNTIME DESTINATION bin)
