# Benchmarks and load tools. Measured figures and the commands that print
# them: docs/performance.md. Not part of the pass/fail suite (except short
# smoke runs registered from tests/).
handlift_unoptimised_when_sanitized()
find_package(benchmark REQUIRED)

if(HANDLIFT_BUILD_MEASUREMENT_PROGRAMS)
  # --- One frame's lift, cold and warm (issue 2) ---
  add_executable(lift_bench lift_bench.cc)
  target_link_libraries(lift_bench PRIVATE handlift_core benchmark::benchmark handlift_warnings)

  # Fast Lifting vs the Ceres reference lifter on a dataset with ground truth.
  add_executable(lift_vs_ceres lift_vs_ceres.cc)
  target_link_libraries(lift_vs_ceres PRIVATE handlift_ceres handlift_core handlift_io
                        absl::str_format absl::strings handlift_warnings)
  target_compile_definitions(lift_vs_ceres PRIVATE HANDLIFT_SHARED_DIR="${HANDLIFT_SHARED_DIR}")

  # --- Auto-calibration from 2D (issue 3): 120 frames calibrate, AddFrame, Solve ---
  add_executable(calibrate_bench calibrate_bench.cc)
  target_link_libraries(calibrate_bench PRIVATE handlift_core benchmark::benchmark
                        handlift_warnings)
endif()

# handlift-loadgen: sessions of synthetic users against a running server.
# handlift_loadgen_lib holds everything but main() for tests/bench.
if(HANDLIFT_BUILD_SERVICE)
  find_package(nlohmann_json 3 REQUIRED)
  add_library(handlift_loadgen_lib STATIC
    loadgen/affinity.cc
    loadgen/histogram.cc
    loadgen/host_probe.cc
    loadgen/loadgen.cc
    loadgen/proc_stats.cc
    loadgen/report.cc
    loadgen/turn_bootstrap.cc)
  target_include_directories(handlift_loadgen_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(handlift_loadgen_lib
    PUBLIC handlift_proto handlift_core gRPC::grpc++ absl::status absl::statusor
    PRIVATE nlohmann_json::nlohmann_json absl::strings absl::str_format absl::synchronization
            absl::time absl::cleanup handlift_warnings)
  add_executable(handlift-loadgen loadgen/main.cc)
  target_link_libraries(handlift-loadgen PRIVATE handlift_loadgen_lib absl::strings absl::synchronization
                      handlift_warnings)
  install(TARGETS handlift-loadgen RUNTIME DESTINATION bin)
endif()
