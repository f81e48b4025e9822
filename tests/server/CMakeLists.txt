# Service tests: unit tests of the server's parts, in-process integration
# tests (a real gRPC server on 127.0.0.1, ephemeral port) and tests of the
# spawned handlift-server binary.
set(HANDLIFT_TEST_PCH_TARGET handlift_service_test_pch)  # these tests link gRPC
add_library(handlift_server_test_util STATIC server_test_util.cc)
handlift_test_code(handlift_server_test_util)
target_link_libraries(handlift_server_test_util PUBLIC handlift_server_lib GTest::gtest
                      PRIVATE handlift_warnings)
target_include_directories(handlift_server_test_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

handlift_add_test(server_convert_test SOURCES convert_test.cc LIBS handlift_server_lib)
handlift_add_test(server_profile_store_test SOURCES profile_store_test.cc
                  LIBS handlift_server_lib SQLite::SQLite3)
handlift_add_test(server_config_test SOURCES config_test.cc LIBS handlift_server_lib)
handlift_add_test(server_pose_pool_test SOURCES pose_pool_test.cc LIBS handlift_server_lib)
handlift_add_test(server_worker_pool_test SOURCES worker_pool_test.cc LIBS handlift_server_lib)
handlift_add_test(server_timer_test SOURCES timer_test.cc LIBS handlift_server_lib)
handlift_add_test(server_service_test SOURCES service_test.cc LIBS handlift_server_test_util)
handlift_add_test(server_spawned_test SOURCES spawned_server_test.cc LIBS handlift_server_test_util)
target_compile_definitions(server_spawned_test PRIVATE
                           HANDLIFT_SERVER_BINARY="$<TARGET_FILE:handlift-server>")
add_dependencies(server_spawned_test handlift-server)

# A measuring tool (not a test): RTT and server CPU per frame of one stream.
if(HANDLIFT_BUILD_MEASUREMENT_PROGRAMS)
  add_executable(server_rtt_probe rtt_probe.cc)
  target_link_libraries(server_rtt_probe PRIVATE handlift_server_test_util handlift_warnings)
endif()
