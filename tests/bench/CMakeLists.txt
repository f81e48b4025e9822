# Tests of bench/ and its reference lifter: the Ceres lifter (tools/ceres)
# and a short handlift-loadgen smoke run against a spawned handlift-server.
handlift_add_test(ceres_lifter_test SOURCES ceres_lifter_test.cc LIBS handlift_ceres handlift_core)
# server/ is configured before tests/, bench/ after (its library is resolved
# at generate time). These link gRPC (the loadgen library).
set(HANDLIFT_TEST_PCH_TARGET handlift_service_test_pch)
if(HANDLIFT_BUILD_SERVICE AND HANDLIFT_BUILD_BENCH)
  handlift_add_test(host_probe_test SOURCES host_probe_test.cc LIBS handlift_loadgen_lib)
  handlift_add_test(affinity_test SOURCES affinity_test.cc LIBS handlift_loadgen_lib)
  handlift_add_test(proc_stats_test SOURCES proc_stats_test.cc LIBS handlift_loadgen_lib)
  handlift_add_test(turn_bootstrap_test SOURCES turn_bootstrap_test.cc LIBS handlift_loadgen_lib)
endif()
if(HANDLIFT_BUILD_SERVICE AND HANDLIFT_BUILD_BENCH AND TARGET handlift-server)
  handlift_add_test(loadgen_smoke_test SOURCES loadgen_smoke_test.cc LIBS handlift_loadgen_lib
                    handlift_client_test_util absl::str_format)
  target_compile_definitions(loadgen_smoke_test PRIVATE
                             HANDLIFT_SERVER_BINARY="$<TARGET_FILE:handlift-server>"
                             HANDLIFT_LOADGEN_BINARY="$<TARGET_FILE:handlift-loadgen>")
  add_dependencies(loadgen_smoke_test handlift-server handlift-loadgen)
endif()
