# Client tests: unit tests of the client's parts (slot, RTT, backoff, C ABI
# error paths, the tool's file readers and --truth scoring), integration
# tests against the handlift-server binary (skipped when it is not built),
# the tool's equality with `handlift lift --sequence`, and the installed
# package.
set(HANDLIFT_TEST_PCH_TARGET handlift_service_test_pch)  # these tests link gRPC
set(HANDLIFT_CLIENT_TEST_DEFS HANDLIFT_CLIENT_BINARY="$<TARGET_FILE:handlift-client>")
if(TARGET handlift-server)
  list(APPEND HANDLIFT_CLIENT_TEST_DEFS HANDLIFT_SERVER_BINARY="$<TARGET_FILE:handlift-server>")
endif()
if(TARGET handlift)
  list(APPEND HANDLIFT_CLIENT_TEST_DEFS HANDLIFT_CLI_BINARY="$<TARGET_FILE:handlift>")
endif()

add_library(handlift_client_test_util STATIC client_test_util.cc)
handlift_test_code(handlift_client_test_util)
target_link_libraries(handlift_client_test_util PUBLIC handlift_client handlift_client_tool_lib
                      PRIVATE handlift_warnings)
target_include_directories(handlift_client_test_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                           PRIVATE ${PROJECT_SOURCE_DIR}/tests)  # spawn_process.h
target_compile_definitions(handlift_client_test_util PRIVATE ${HANDLIFT_CLIENT_TEST_DEFS}
                           HANDLIFT_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

set(HANDLIFT_CLIENT_SRC ${PROJECT_SOURCE_DIR}/client/src)
handlift_add_test(client_rtt_stats_test SOURCES rtt_stats_test.cc LIBS handlift_client)
handlift_add_test(client_backoff_test SOURCES backoff_test.cc LIBS handlift_client)
foreach(t client_rtt_stats_test client_backoff_test)
  target_include_directories(${t} PRIVATE ${HANDLIFT_CLIENT_SRC})
endforeach()
handlift_add_test(client_c_api_test SOURCES c_api_test.cc LIBS handlift_client)
handlift_add_test(client_accuracy_test SOURCES accuracy_test.cc LIBS handlift_client_tool_lib)
# Compares with handlift_io and with the server's proto conversion.
if(TARGET handlift_server_lib)
  handlift_add_test(client_tool_files_test SOURCES tool_files_test.cc
                    LIBS handlift_client_test_util handlift_io handlift_server_lib)
else()
  message(STATUS "client_tool_files_test not built: it needs handlift_server_lib (server/)")
endif()
handlift_add_test(client_integration_test SOURCES client_integration_test.cc
                  LIBS handlift_client_test_util)
handlift_add_test(client_tool_test SOURCES client_tool_test.cc LIBS handlift_client_test_util)
# The binaries these run must be built with the tests.
foreach(bin handlift-server handlift-client handlift)
  if(TARGET ${bin})
    add_dependencies(client_integration_test ${bin})
    add_dependencies(client_tool_test ${bin})
  endif()
endforeach()

add_test(NAME client_install_test
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${CMAKE_BINARY_DIR}
                 ${CMAKE_SOURCE_DIR} $<$<TARGET_EXISTS:handlift-server>:$<TARGET_FILE:handlift-server>>)
set_tests_properties(client_install_test PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
